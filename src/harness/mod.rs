//! Trajectories, the shared controller, the engines behind one trait, and
//! the run loop that drives them.

pub mod analysis;
#[cfg(feature = "record")]
pub mod bench;
pub mod bondgraph_engine;
pub mod budget;
pub mod compare;
pub mod controller;
pub mod engine;
pub mod graph_run;
pub mod identify;
pub mod mujoco_engine;
pub mod paper_report;
pub mod plot;
pub mod progress;
pub mod provenance;
#[cfg(feature = "record")]
pub mod record;
pub mod run_dir;
pub mod scenario;
pub mod sweep;
pub mod trajectory;
pub mod verify;

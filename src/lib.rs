#![doc = include_str!("../README.md")]
#![warn(missing_docs)]

pub mod arm;
pub mod bondgraph;
#[cfg(feature = "record")]
pub mod cli;
pub mod harness;
pub mod input;
pub mod linalg;
pub mod mujoco;
pub mod names;
pub mod output;
pub mod process;
pub mod robot;
pub mod run;

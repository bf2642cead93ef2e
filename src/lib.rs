#![doc = include_str!("../README.md")]
#![warn(missing_docs)]
// Numerical kernels index several parallel arrays with one counter; an
// iterator chain over four zipped slices reads worse than the loop.
#![allow(clippy::needless_range_loop)]

pub mod arm;
pub mod bondgraph;
pub mod harness;
pub mod mujoco;
pub mod output;

//! The paper's motions of joints V and VI: constant speed over the stroke
//! of each joint (V: 180 degrees, VI: 360 degrees in 12 s, from the
//! parameter file), alone or together.

use std::fmt;

use super::params::ArmParams;
use crate::harness::trajectory::{RampedMove, Trajectory};

/// Which joints move (the others hold their start angle).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, clap::ValueEnum)]
pub enum Motion {
    /// Joint V turns its stroke (180 deg); joint VI holds.
    V,
    /// Joint VI turns its stroke (360 deg); joint V holds.
    Vi,
    /// Both joints turn together.
    Both,
}

impl Motion {
    /// All motions.
    pub const ALL: [Motion; 3] = [Motion::V, Motion::Vi, Motion::Both];

    /// Lower-case name for files and the command line.
    pub fn name(self) -> &'static str {
        match self {
            Motion::V => "v",
            Motion::Vi => "vi",
            Motion::Both => "both",
        }
    }

    /// Whether joint `k` (0: V, 1: VI) moves.
    pub fn moves(self, k: usize) -> bool {
        matches!(
            (self, k),
            (Motion::Both, _) | (Motion::V, 0) | (Motion::Vi, 1)
        )
    }
}

impl serde::Serialize for Motion {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.name())
    }
}

impl fmt::Display for Motion {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl Motion {
    /// This motion for the arm in the parameter file: each joint that
    /// moves turns its stroke from its start over the file's duration with
    /// its ramps; the other holds its start angle.
    pub fn trajectory(self, params: &ArmParams) -> Trajectory {
        let mk = |k: usize, start: f64, stroke: f64| RampedMove {
            start,
            stroke: if self.moves(k) { stroke } else { 0.0 },
            duration: params.motion.duration,
            ramp: params.motion.ramp,
        };
        Trajectory {
            joints: vec![
                mk(0, params.joint5.start, params.joint5.stroke),
                mk(1, params.joint6.start, params.joint6.stroke),
            ],
        }
    }
}

//! The paper's constant-speed motions with a short raised-cosine start-up
//! (and stop) ramp: velocity rises smoothly from 0 to a constant speed, holds
//! it, and falls back to 0 at the end, so the joint turns exactly its stroke.

use std::f64::consts::PI;
use std::fmt;

use crate::arm::params::ArmParams;

/// Which joints move (the others hold their start angle).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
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

/// Reference angle, speed and acceleration of one joint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reference {
    /// Angle, rad.
    pub q: f64,
    /// Speed, rad/s.
    pub qd: f64,
    /// Acceleration, rad/s^2.
    pub qdd: f64,
}

/// A raised-cosine-ramped constant-speed move of one joint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RampedMove {
    /// Start angle, rad.
    pub start: f64,
    /// Signed stroke, rad (0 holds the start angle).
    pub stroke: f64,
    /// Duration, s.
    pub duration: f64,
    /// Ramp length at each end, s (0 gives a step in speed).
    pub ramp: f64,
}

impl RampedMove {
    /// The constant speed between the ramps, rad/s.
    pub fn cruise_speed(&self) -> f64 {
        self.stroke / (self.duration - self.ramp)
    }

    /// Reference at time `t` (before 0: at rest at the start; after the end: at rest at the end).
    pub fn at(&self, t: f64) -> Reference {
        let v = self.cruise_speed();
        let (tr, te) = (self.ramp, self.duration);
        if t <= 0.0 {
            return Reference {
                q: self.start,
                qd: 0.0,
                qdd: 0.0,
            };
        }
        if t >= te {
            return Reference {
                q: self.start + self.stroke,
                qd: 0.0,
                qdd: 0.0,
            };
        }
        // Distance covered by one full ramp: v tr / 2.
        if t < tr {
            let w = PI / tr;
            Reference {
                q: self.start + v * (t / 2.0 - (w * t).sin() / (2.0 * w)),
                qd: v * (1.0 - (w * t).cos()) / 2.0,
                qdd: v * w * (w * t).sin() / 2.0,
            }
        } else if t <= te - tr {
            Reference {
                q: self.start + v * (tr / 2.0 + (t - tr)),
                qd: v,
                qdd: 0.0,
            }
        } else {
            // Mirror of the start ramp about the end.
            let r = self.at(te - t);
            Reference {
                q: self.start + self.stroke - (r.q - self.start),
                qd: r.qd,
                qdd: -r.qdd,
            }
        }
    }
}

/// The reference for both joints.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Trajectory {
    /// Joint V and joint VI moves.
    pub joints: [RampedMove; 2],
}

impl Trajectory {
    /// The paper's motion for the arm in the parameter file.
    pub fn paper(params: &ArmParams, motion: Motion) -> Trajectory {
        let mk = |k: usize, start: f64, stroke: f64| RampedMove {
            start,
            stroke: if motion.moves(k) { stroke } else { 0.0 },
            duration: params.motion.duration,
            ramp: params.motion.ramp,
        };
        Trajectory {
            joints: [
                mk(0, params.joint5.start, params.joint5.stroke),
                mk(1, params.joint6.start, params.joint6.stroke),
            ],
        }
    }

    /// The start angles.
    pub fn start(&self) -> [f64; 2] {
        [self.joints[0].start, self.joints[1].start]
    }

    /// Duration, s.
    pub fn duration(&self) -> f64 {
        self.joints[0].duration
    }

    /// References for both joints at time `t`.
    pub fn at(&self, t: f64) -> [Reference; 2] {
        [self.joints[0].at(t), self.joints[1].at(t)]
    }
}

//! Reference motions: per joint a constant-speed move with a short
//! raised-cosine start-up (and stop) ramp: velocity rises smoothly from 0 to
//! a constant speed, holds it, and falls back to 0 at the end, so the joint
//! turns exactly its stroke. The default sweeps of any robot, and motions
//! read from a trajectory file.

use std::f64::consts::PI;

use crate::robot::Robot;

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

/// The reference for every joint, in the robot's order.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    /// One move per joint (stroke 0 holds it).
    pub joints: Vec<RampedMove>,
}

impl Trajectory {
    /// The start coordinates.
    pub fn start(&self) -> Vec<f64> {
        self.joints.iter().map(|j| j.start).collect()
    }

    /// The end coordinates.
    pub fn end(&self) -> Vec<f64> {
        self.joints.iter().map(|j| j.start + j.stroke).collect()
    }

    /// Duration, s (the longest move).
    pub fn duration(&self) -> f64 {
        self.joints.iter().map(|j| j.duration).fold(0.0, f64::max)
    }

    /// References for every joint at time `t`.
    pub fn at(&self, t: f64) -> Vec<Reference> {
        self.joints.iter().map(|j| j.at(t)).collect()
    }

    /// [`Trajectory::at`] into `out`, its allocation reused.
    pub fn at_into(&self, t: f64, out: &mut Vec<Reference>) {
        out.clear();
        out.extend(self.joints.iter().map(|j| j.at(t)));
    }

    /// Checks the reference against the robot's joint limits. Each move is
    /// monotone, so its two ends bound it.
    pub fn check_limits(&self, robot: &Robot) -> Result<(), MotionError> {
        if self.joints.len() != robot.joints.len() {
            return Err(MotionError::Joints {
                trajectory: self.joints.len(),
                robot: robot.joints.len(),
            });
        }
        robot.check_limits(&self.start(), "the trajectory's start")?;
        Ok(robot.check_limits(&self.end(), "the trajectory's end")?)
    }
}

/// A trajectory that does not fit its robot.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MotionError {
    /// A move per joint is needed.
    #[error("the trajectory has {trajectory} joints, the robot {robot}")]
    Joints {
        /// Moves in the trajectory.
        trajectory: usize,
        /// Joints of the robot.
        robot: usize,
    },
    /// A move leaves a joint's limits.
    #[error(transparent)]
    Limits(#[from] crate::robot::OutOfLimits),
}

/// Timing of the default sweeps: 3 s with 0.75 s raised-cosine ramps.
pub const SWEEP_DURATION: f64 = 3.0;
/// Ramp of the default sweeps, s.
pub const SWEEP_RAMP: f64 = 0.75;
/// Largest stroke of a default sweep: 1 rad for a hinge, 0.1 m for a slider.
pub const SWEEP_STROKE: (f64, f64) = (1.0, 0.1);

/// The default motions for a robot: a smooth sweep of each joint alone
/// (named after the joint), then all together (`all_joints`). Each sweep starts at
/// 0 (or the middle of the limits when 0 is outside them), turns at most
/// [`SWEEP_STROKE`] and at most a quarter of the limit range towards the
/// farther limit, and is slowed until its cruise speed is at most half the
/// URDF's velocity limit; a joint's own sweep lasts as long as that takes
/// ([`SWEEP_DURATION`] at least), `all_joints` as long as the slowest's.
pub fn default_sweeps(robot: &Robot) -> Vec<(String, Trajectory)> {
    let moves: Vec<RampedMove> = robot
        .joints
        .iter()
        .map(|j| {
            let max = if j.kind.is_rotational() {
                SWEEP_STROKE.0
            } else {
                SWEEP_STROKE.1
            };
            let (start, stroke) = match j.limits {
                None => (0.0, max),
                Some((lo, hi)) => {
                    let start = j.rest();
                    let (up, down) = (hi - start, start - lo);
                    let room = 0.25 * (hi - lo);
                    if up >= down {
                        (start, max.min(room).min(up))
                    } else {
                        (start, -max.min(room).min(down))
                    }
                }
            };
            let mut duration = SWEEP_DURATION;
            if let Some(v) = j.velocity {
                let cruise = stroke.abs() / (duration - SWEEP_RAMP);
                if cruise > 0.5 * v {
                    duration = SWEEP_RAMP + stroke.abs() / (0.5 * v);
                }
            }
            RampedMove {
                start,
                stroke,
                duration,
                ramp: SWEEP_RAMP,
            }
        })
        .collect();
    // A joint's own sweep lasts as long as its move needs, the others held
    // for as long; only `all_joints` waits for the slowest (the PR2's
    // torso lift, 0.0775 m at half its 0.013 m/s, made every one of its
    // sweeps 12.7 s long, where most need 3).
    let duration = moves.iter().map(|m| m.duration).fold(0.0, f64::max);
    let mut out = Vec::with_capacity(robot.joints.len() + 1);
    for (k, j) in robot.joints.iter().enumerate() {
        let own = moves[k].duration;
        let joints = moves
            .iter()
            .enumerate()
            .map(|(i, m)| {
                if i == k {
                    *m
                } else {
                    RampedMove {
                        stroke: 0.0,
                        duration: own,
                        ..*m
                    }
                }
            })
            .collect();
        out.push((j.name.clone(), Trajectory { joints }));
    }
    out.push((
        "all_joints".to_owned(),
        Trajectory {
            joints: moves
                .iter()
                .map(|m| RampedMove { duration, ..*m })
                .collect(),
        },
    ));
    out
}

/// A trajectory file that cannot be used, naming the file and the field.
#[derive(Debug, thiserror::Error)]
#[error("trajectory file {path}: {message}")]
pub struct TrajectoryError {
    /// The file.
    pub path: std::path::PathBuf,
    /// What is wrong, naming the motion and joint.
    pub message: String,
}

#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMotions {
    motion: Vec<RawMotion>,
}

#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMotion {
    name: String,
    duration: RawValue,
    ramp: RawValue,
    joints: std::collections::BTreeMap<String, RawMove>,
}

#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMove {
    from: RawValue,
    to: RawValue,
}

#[derive(Debug, Clone, Copy, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct RawValue {
    value: f64,
    unit: Unit,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize)]
enum Unit {
    #[serde(rename = "s")]
    S,
    #[serde(rename = "rad")]
    Rad,
    #[serde(rename = "deg")]
    Deg,
    #[serde(rename = "m")]
    M,
}

/// Largest trajectory file read, bytes.
pub const MAX_TRAJECTORY_BYTES: u64 = 1 << 20;

/// Reads motions for `robot` from the text of a TOML file (`path` names it
/// in errors):
///
/// ```toml
/// [[motion]]
/// name = "reach"
/// duration = { value = 4.0, unit = "s" }
/// ramp = { value = 1.0, unit = "s" }        # raised-cosine ramp at each end
/// [motion.joints.shoulder_pan_joint]
/// from = { value = 0.0, unit = "deg" }      # rad or deg; m for a slider
/// to = { value = 30.0, unit = "deg" }
/// ```
///
/// A joint a motion does not list holds 0 (the middle of its limits when 0
/// is outside them). Errors name the motion and the joint: an unknown joint,
/// a unit that does not fit it, a non-finite value, a ramp longer than half
/// the duration, a cruise speed above the URDF's velocity limit. The
/// scenario then checks every move against the joint limits.
pub fn load_motions(
    text: &str,
    path: &std::path::Path,
    robot: &Robot,
) -> Result<Vec<(String, Trajectory)>, TrajectoryError> {
    let err = |message: String| TrajectoryError {
        path: path.to_owned(),
        message,
    };
    let raw: RawMotions = toml::from_str(text).map_err(|e| err(e.to_string()))?;
    if raw.motion.is_empty() {
        return Err(err("has no [[motion]]".into()));
    }
    let mut out: Vec<(String, Trajectory)> = Vec::with_capacity(raw.motion.len());
    // Names seen: a hash set, so n motions cost O(n), not O(n^2).
    let mut names = std::collections::HashSet::with_capacity(raw.motion.len());
    for m in raw.motion {
        let at = |what: &str| format!("motion `{}`: {what}", m.name);
        if !names.insert(m.name.clone()) {
            return Err(err(at(
                "is the name of an earlier [[motion]] too: give each its own",
            )));
        }
        let seconds = |v: RawValue, what: &str| -> Result<f64, TrajectoryError> {
            if v.unit != Unit::S || !v.value.is_finite() || v.value < 0.0 {
                return Err(err(at(&format!(
                    "{what} must be a finite time >= 0 in \"s\", got {} {:?}",
                    v.value, v.unit
                ))));
            }
            Ok(v.value)
        };
        let duration = seconds(m.duration, "duration")?;
        let ramp = seconds(m.ramp, "ramp")?;
        if duration <= 0.0 || ramp > 0.5 * duration {
            return Err(err(at(&format!(
                "needs duration > 0 and ramp <= duration / 2, got {duration} s and {ramp} s"
            ))));
        }
        if let Some(unknown) = m.joints.keys().find(|n| robot.joint_index(n).is_none()) {
            return Err(err(at(&format!(
                "the robot has no moving joint `{unknown}` (its joints: {})",
                robot.joint_names().join(", ")
            ))));
        }
        let mut joints = Vec::with_capacity(robot.joints.len());
        for j in &robot.joints {
            let rest = j.rest();
            let (start, end) = match m.joints.get(&j.name) {
                None => (rest, rest),
                Some(mv) => {
                    let coord = |v: RawValue, what: &str| -> Result<f64, TrajectoryError> {
                        let x = match (v.unit, j.kind.is_rotational()) {
                            (Unit::Rad, true) | (Unit::M, false) => v.value,
                            (Unit::Deg, true) => v.value.to_radians(),
                            _ => {
                                return Err(err(at(&format!(
                                    "joint `{}`: {what} in {:?} does not fit a {:?} joint ({})",
                                    j.name,
                                    v.unit,
                                    j.kind,
                                    j.kind.unit()
                                ))));
                            }
                        };
                        if !x.is_finite() {
                            return Err(err(at(&format!(
                                "joint `{}`: {what} is not finite",
                                j.name
                            ))));
                        }
                        Ok(x)
                    };
                    (coord(mv.from, "from")?, coord(mv.to, "to")?)
                }
            };
            let mv = RampedMove {
                start,
                stroke: end - start,
                duration,
                ramp,
            };
            if let Some(vmax) = j.velocity {
                let cruise = mv.cruise_speed().abs();
                if cruise > vmax {
                    return Err(err(at(&format!(
                        "joint `{}` would cruise at {cruise} {}/s, above its velocity limit {vmax}",
                        j.name,
                        j.kind.unit()
                    ))));
                }
            }
            joints.push(mv);
        }
        out.push((m.name, Trajectory { joints }));
    }
    Ok(out)
}

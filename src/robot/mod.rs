//! One robot model, read once from any fixed-base URDF (with urdf-rs) plus an
//! optional drive file, validated once, and read by everything downstream:
//! the MJCF writer ([`mjcf`]), the bond-graph generator ([`bondgraph`]), the
//! harness and the recorder. It knows nothing of any particular arm.
//!
//! What it represents: a kinematic tree (serial chains and branches) of
//! rigid bodies with revolute, continuous and prismatic joints. A link
//! attached by a `fixed` joint is kept as a rigid body welded to its parent
//! (its own mass, centre of mass and inertia, moving with the parent), as
//! MuJoCo's MJCF does with a body that has no joint; this is the same
//! dynamics as merging it into the parent's inertia, without re-rounding the
//! parent's tensor. Links welded to the world (the root and anything fixed to
//! it) do not move and carry no dynamics. A massless welded link (a URDF
//! frame such as `tool0`) is dropped.
//!
//! Ignored for dynamics, without failing: meshes (and `package://` paths),
//! collisions, transmissions, gazebo tags, materials, joint `effort` beyond
//! the command clamp. A `<mimic>` joint (a gripper's second finger, a
//! hand's coupled knuckle) is a [`Follower`]: its coordinate is
//! `multiplier * leader + offset`, it has no state of its own, and the
//! leader's limits are narrowed so that the follower stays within its own.
//! A moving link whose own inertia is a point mass's or a rod's (a
//! principal moment of zero, or below MuJoCo's `mjMINVAL`) is kept when the
//! links welded to it make the whole a rigid body, as MuJoCo checks a
//! moving body, with a note. Refused with an error naming the joint or
//! link: floating and planar joints, a moving link with no mass, a moving
//! link's inertia that no rigid body has (with what is welded to it),
//! non-finite numbers, inconsistent limits, zero axes, loops, several
//! roots. A welded link whose inertia is not a rigid body's,
//! or is below what MuJoCo accepts, is merged into the body it is welded to
//! (with a note in [`Robot::notes`]); the merged body is then checked.
//!
//! Joint limits are *checked, not enforced*, in both engines alike: the MJCF
//! declares every joint unlimited, the bond graph has no limit element, and
//! the harness refuses a trajectory whose reference leaves a joint's limits
//! (and reports any sample of either engine that does).

pub mod bondgraph;
pub mod drives;
pub mod export;
pub mod kinematics;
pub mod mjcf;
pub mod xml_outline;

use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Rotation3, Vector3};

pub use drives::{Drive, DriveFile};

/// Largest URDF file read, bytes: a robot description is kilobytes; this
/// bound keeps a wrong path (a device, a huge log) from exhausting memory.
pub const MAX_URDF_BYTES: u64 = 16 << 20;

/// An error reading a robot, naming the file and the element.
#[derive(Debug, thiserror::Error)]
pub enum RobotError {
    /// The file could not be read.
    #[error(transparent)]
    Io(#[from] crate::input::InputError),
    /// urdf-rs could not parse the file.
    #[error("URDF {path}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// urdf-rs's message.
        message: String,
    },
    /// An element of the URDF (or of the drive file) is unusable.
    #[error("{path}: {element}: {message}")]
    Element {
        /// The file.
        path: PathBuf,
        /// The element, e.g. `joint "elbow"` or `link "rod6"`.
        element: String,
        /// What is wrong.
        message: String,
    },
}

/// The kind of a moving joint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointKind {
    /// A hinge with limits.
    Revolute,
    /// A hinge without limits.
    Continuous,
    /// A slider along its axis.
    Prismatic,
}

impl JointKind {
    /// Whether the joint turns (its coordinate is an angle, its effort a torque).
    pub fn is_rotational(self) -> bool {
        !matches!(self, JointKind::Prismatic)
    }

    /// The unit of the joint coordinate.
    pub fn unit(self) -> &'static str {
        if self.is_rotational() { "rad" } else { "m" }
    }

    /// The unit of the joint effort.
    pub fn effort_unit(self) -> &'static str {
        if self.is_rotational() { "N m" } else { "N" }
    }
}

/// A moving joint.
#[derive(Debug, Clone, PartialEq)]
pub struct Joint {
    /// URDF joint name.
    pub name: String,
    /// Revolute, continuous or prismatic.
    pub kind: JointKind,
    /// Unit axis in the child body's frame.
    pub axis: Vector3<f64>,
    /// The body it moves.
    pub body: usize,
    /// Viscous friction (URDF `<dynamics damping>`), N m s/rad or N s/m.
    pub damping: f64,
    /// Coulomb friction (URDF `<dynamics friction>`), smoothed: both engines
    /// apply `-friction.force * tanh(qd / friction.speed)`.
    pub friction: Option<Friction>,
    /// Position limits `(lower, upper)`, rad or m (revolute and prismatic).
    pub limits: Option<(f64, f64)>,
    /// Effort limit from the URDF, N m or N (clamps the torque command).
    pub effort: Option<f64>,
    /// Speed limit from the URDF, rad/s or m/s (bounds default trajectories).
    pub velocity: Option<f64>,
    /// The drive train, when the drive file gives one.
    pub drive: Option<Drive>,
}

impl Joint {
    /// Where the joint rests: 0, or the middle of its limits when 0 is
    /// outside them (the start of the default motions, the coordinate of a
    /// joint a motion does not list, where `--lock` welds it).
    pub fn rest(&self) -> f64 {
        match self.limits {
            Some((lo, hi)) if !(lo..=hi).contains(&0.0) => 0.5 * (lo + hi),
            _ => 0.0,
        }
    }
}

/// A joint's Coulomb friction, smoothed so both engines can apply the same
/// law at every stage of a step: `tau = -force * tanh(qd / speed)`, the
/// Coulomb force at speeds well above `speed`, viscous with slope
/// `force / speed` below it. (MuJoCo's own `frictionloss` is a soft
/// constraint whose force depends on its solver's settings; the bond graph
/// cannot follow it step for step.)
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Friction {
    /// The Coulomb force (torque), N or N m.
    pub force: f64,
    /// The smoothing speed, m/s or rad/s.
    pub speed: f64,
}

impl Friction {
    /// The friction torque (force) at joint speed `qd`.
    #[inline]
    pub fn torque(&self, qd: f64) -> f64 {
        -self.force * (qd / self.speed).tanh()
    }
}

/// The smoothing speed of Coulomb friction, rad/s (m/s on a prismatic
/// joint). An assumption: a URDF gives the Coulomb force only. 0.1 keeps
/// the law's slope at rest, `force / speed`, within an order of magnitude
/// of the damping published beside it (xArm7: friction 1 N m, damping 10 N m
/// s/rad; Unitree Z1: 1 to 2 N m, damping 1 to 2), so the default step
/// resolves it, while the default sweeps (peak speeds near 1 rad/s) spend
/// most of their time in the Coulomb regime.
pub const FRICTION_SMOOTHING_SPEED: f64 = 0.1;

/// A rigid body.
#[derive(Debug, Clone, PartialEq)]
pub struct Body {
    /// URDF link name.
    pub name: String,
    /// Parent body, `None` when attached to the world.
    pub parent: Option<usize>,
    /// The joint that moves it relative to its parent; `None` when welded.
    pub joint: Option<usize>,
    /// Joint frame origin in the parent frame, m.
    pub origin: Vector3<f64>,
    /// Joint frame orientation in the parent frame.
    pub rotation: Matrix3<f64>,
    /// Mass, kg.
    pub mass: f64,
    /// Centre of mass in the body frame, m.
    pub com: Vector3<f64>,
    /// Inertia tensor about the centre of mass in the body frame, kg m^2.
    pub inertia: Matrix3<f64>,
    /// Principal axes in the body frame (columns; a proper rotation).
    pub principal_axes: Matrix3<f64>,
    /// Principal moments, kg m^2.
    pub principal: [f64; 3],
    /// The mimic joint that moves it relative to its parent (an index into
    /// [`Robot::followers`]); `joint` is then `None`.
    pub follower: Option<usize>,
    /// Visual shapes in the body frame, for drawing only.
    pub visuals: Vec<Visual>,
}

/// A `<mimic>` joint: it moves its body with coordinate
/// `multiplier * q_leader + offset`, so it is no degree of freedom. In the
/// bond graph its junction's flow is a transformer of the leader's; in
/// MuJoCo it is a joint held to the leader by an equality constraint.
#[derive(Debug, Clone, PartialEq)]
pub struct Follower {
    /// The joint as the file describes it (its `drive` is always `None`:
    /// the leader's drive moves it).
    pub joint: Joint,
    /// The independent joint it follows (an index into [`Robot::joints`];
    /// a chain of mimics is resolved to its first leader).
    pub leader: usize,
    /// `q = multiplier * q_leader + offset`; never 0.
    pub multiplier: f64,
    /// Offset, rad or m.
    pub offset: f64,
}

impl Follower {
    /// Its coordinate where the leader's is `q_leader`.
    pub fn coordinate<S: kinematics::Scalar>(&self, q_leader: S) -> S {
        if self.multiplier == 1.0 && self.offset == 0.0 {
            q_leader
        } else {
            q_leader * S::from(self.multiplier) + S::from(self.offset)
        }
    }
}

/// A visual shape (meshes are skipped).
#[derive(Debug, Clone, PartialEq)]
pub struct Visual {
    /// Position in the body frame, m.
    pub origin: Vector3<f64>,
    /// Orientation `(roll, pitch, yaw)` in the body frame, rad.
    pub rpy: [f64; 3],
    /// The shape.
    pub shape: Shape,
}

/// A visual geometry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Shape {
    /// Full side lengths, m.
    Box([f64; 3]),
    /// Radius and length along z, m.
    Cylinder(f64, f64),
    /// Radius and length of the cylindrical part along z, m.
    Capsule(f64, f64),
    /// Radius, m.
    Sphere(f64),
}

/// A fixed-base robot: bodies (parents before children) and moving joints.
#[derive(Debug, Clone, PartialEq)]
pub struct Robot {
    /// The URDF's robot name.
    pub name: String,
    /// The file it came from (for messages).
    pub source: PathBuf,
    /// Bodies, parents before children.
    pub bodies: Vec<Body>,
    /// Moving joints, in the order their bodies appear (depth first): the
    /// degrees of freedom.
    pub joints: Vec<Joint>,
    /// Mimic joints, in the order their bodies appear: each moves with an
    /// independent joint and adds no degree of freedom.
    pub followers: Vec<Follower>,
    /// What reading changed from the file, one sentence each (a welded
    /// link whose inertia is not a rigid body's merged into its parent);
    /// the commands print them as notes.
    pub notes: Vec<String>,
}

/// Largest depth of the kinematic tree: deeper trees are refused rather
/// than walked (a URDF nested tens of thousands deep is not a robot).
pub const MAX_TREE_DEPTH: usize = 1000;

impl Robot {
    /// Reads a URDF file and an optional drive file.
    pub fn from_urdf_file(path: &Path, drives: Option<&DriveFile>) -> Result<Robot, RobotError> {
        let source = crate::input::Source::read(path, MAX_URDF_BYTES)?;
        Self::from_urdf_str(&source.text, path, drives)
    }

    /// Reads URDF text; `path` names it in errors.
    pub fn from_urdf_str(
        text: &str,
        path: &Path,
        drives: Option<&DriveFile>,
    ) -> Result<Robot, RobotError> {
        let outline = xml_outline::outline(text);
        if let Some(message) = xml_outline::refusal(&outline) {
            return Err(RobotError::Parse {
                path: path.to_owned(),
                message,
            });
        }
        let cleaned;
        let text = if outline.bare_textures.is_empty() {
            text
        } else {
            cleaned = xml_outline::without(text, &outline.bare_textures);
            &cleaned
        };
        let urdf = urdf_rs::read_from_string(text).map_err(|e| RobotError::Parse {
            path: path.to_owned(),
            message: e.to_string(),
        })?;
        let mut robot = Reader { path }.read(&urdf)?;
        if !outline.bare_textures.is_empty() {
            robot.notes.push(format!(
                "{} <texture> element(s) without a filename (a material's, visual only) ignored",
                outline.bare_textures.len()
            ));
        }
        if let Some(d) = drives {
            d.attach(&mut robot)?;
        }
        Ok(robot)
    }

    /// Welds joint `name` at coordinate `at` (rad or m; `None`: 0, or the
    /// middle of its limits when 0 is outside them), as if the file made it
    /// fixed there: its body keeps its pose at `at` relative to its parent
    /// and moves with it; the joint's followers are welded where their
    /// mimic puts them, and a drive on it is dropped. A user who wants the
    /// arm without its gripper locks the gripper (`--lock`). Errors name
    /// the joint: no such moving joint, a mimic joint (lock its leader), a
    /// position outside the limits, the last moving joint. O(bodies).
    pub fn lock(&mut self, name: &str, at: Option<f64>) -> Result<(), RobotError> {
        let err = |message: String| RobotError::Element {
            path: self.source.clone(),
            element: format!("joint \"{name}\""),
            message,
        };
        let Some(k) = self.joint_index(name) else {
            return Err(err(
                match self.followers.iter().find(|f| f.joint.name == name) {
                    Some(f) => format!(
                        "cannot be locked alone: it mimics \"{}\" (lock that joint, and it is locked with it)",
                        self.joints[f.leader].name
                    ),
                    None => format!(
                        "--lock: the robot has no moving joint of this name (its moving joints: {})",
                        self.joint_names().join(", ")
                    ),
                },
            ));
        };
        if self.joints.len() == 1 {
            return Err(err(
                "--lock: it is the robot's only moving joint, and a robot with none has nothing to verify"
                    .into(),
            ));
        }
        let joint = self.joints[k].clone();
        let q = at.unwrap_or_else(|| joint.rest());
        if !q.is_finite() {
            return Err(err(format!("--lock: the position must be finite, got {q}")));
        }
        if let Some((lo, hi)) = joint.limits
            && !within_limits(lo, hi, q)
        {
            return Err(err(format!(
                "--lock: {q} {} is outside its limits [{lo}, {hi}]",
                joint.kind.unit()
            )));
        }
        if joint.drive.is_some() {
            self.notes
                .push(format!("joint \"{name}\" is locked: its drive is dropped"));
        }
        let weld = |body: &mut Body, j: &Joint, q: f64| match j.kind {
            JointKind::Prismatic => body.origin += body.rotation * j.axis * q,
            _ => {
                body.rotation *=
                    Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(j.axis), q)
                        .into_inner()
            }
        };
        weld(&mut self.bodies[joint.body], &joint, q);
        self.bodies[joint.body].joint = None;
        // The followers of the locked joint are welded with it.
        let mut kept = Vec::with_capacity(self.followers.len());
        let mut new_index = vec![None; self.followers.len()];
        for (f, x) in std::mem::take(&mut self.followers).into_iter().enumerate() {
            if x.leader == k {
                let qf = x.coordinate(q);
                weld(&mut self.bodies[x.joint.body], &x.joint, qf);
                self.bodies[x.joint.body].follower = None;
                self.notes.push(format!(
                    "joint \"{}\", which mimics \"{name}\", is locked with it at {qf} {}",
                    x.joint.name,
                    x.joint.kind.unit()
                ));
            } else {
                new_index[f] = Some(kept.len());
                kept.push(Follower {
                    leader: if x.leader > k { x.leader - 1 } else { x.leader },
                    ..x
                });
            }
        }
        self.followers = kept;
        self.joints.remove(k);
        for b in &mut self.bodies {
            if let Some(j) = b.joint
                && j > k
            {
                b.joint = Some(j - 1);
            }
            if let Some(f) = b.follower {
                b.follower = new_index[f];
            }
        }
        self.notes.push(format!(
            "joint \"{name}\" is locked at {q} {}: welded there, as if the file made it fixed",
            joint.kind.unit()
        ));
        Ok(())
    }

    /// Joint names, in order.
    pub fn joint_names(&self) -> Vec<String> {
        self.joints.iter().map(|j| j.name.clone()).collect()
    }

    /// For each body that a joint moves, or that hangs from the world: the
    /// mass, the principal moments about the common centre of mass and the
    /// count of the bodies welded to it (its descendants through fixed
    /// joints), all together, as MuJoCo's compiler checks a moving body.
    /// `None` for a welded body. `O(bodies)`.
    pub fn weld_composites(&self) -> Vec<Option<(f64, [f64; 3], usize)>> {
        let n = self.bodies.len();
        let mut root = vec![0usize; n];
        let mut pose = vec![(Matrix3::identity(), Vector3::zeros()); n];
        let mut members: Vec<Vec<usize>> = vec![Vec::new(); n];
        for (i, b) in self.bodies.iter().enumerate() {
            match (b.parent, self.joint_of(b).is_none()) {
                (Some(p), true) => {
                    root[i] = root[p];
                    let (rp, pp) = pose[p];
                    pose[i] = (rp * b.rotation, pp + rp * b.origin);
                }
                _ => root[i] = i,
            }
            members[root[i]].push(i);
        }
        (0..n)
            .map(|b| {
                if root[b] != b {
                    return None;
                }
                let parts: Vec<(f64, Vector3<f64>, Matrix3<f64>)> = members[b]
                    .iter()
                    .map(|&i| {
                        let (r, p) = pose[i];
                        let body = &self.bodies[i];
                        (
                            body.mass,
                            p + r * body.com,
                            r * body.inertia * r.transpose(),
                        )
                    })
                    .collect();
                let mass: f64 = parts.iter().map(|x| x.0).sum();
                if mass <= 0.0 {
                    return Some((0.0, [0.0; 3], members[b].len() - 1));
                }
                let com = parts.iter().map(|x| x.1 * x.0).sum::<Vector3<f64>>() / mass;
                let total: Matrix3<f64> = parts
                    .iter()
                    .map(|(m, c, i)| i + parallel_axis(c - com) * *m)
                    .sum();
                Some((mass, principal_of(&total).0, members[b].len() - 1))
            })
            .collect()
    }

    /// The bodies whose mass properties MuJoCo's compiler refuses, each
    /// with the mass (kg) and principal moments (kg m^2, in the body's
    /// principal order) its MJCF carries in their place: moments that
    /// break the triangle inequality `A + B >= C` (no real body has them;
    /// also moments on its edge whose sum rounds below `C`, as MuJoCo
    /// checks without slack; the largest lowered to the sum of the other
    /// two), and a moving body
    /// that with what is welded to it has a mass or a moment below
    /// `mjMINVAL` (a massless link between two joints, a point mass or a
    /// rod on a joint: each value below raised to [`PLACEHOLDER_MOMENT`] or
    /// [`PLACEHOLDER_MASS`]). The dynamics of both engines are defined with
    /// the published values (the mass matrix stays positive definite where
    /// the joints move inertia); MuJoCo computes with them once they are
    /// written into its compiled model ([`mjcf::load`]). `O(bodies)`.
    pub fn mujoco_placeholders(&self) -> Vec<(usize, f64, [f64; 3])> {
        let composites = self.weld_composites();
        self.bodies
            .iter()
            .enumerate()
            .filter_map(|(i, b)| {
                let mut ev = b.principal;
                ev.sort_by(f64::total_cmp);
                // MuJoCo checks A + B >= C without slack, so a body on
                // the triangle's edge whose sum rounds down is refused too.
                let unphysical = b.mass > 0.0 && ev[0] > 0.0 && ev[0] + ev[1] < ev[2];
                let too_small = self.joint_of(b).is_some()
                    && composites[i]
                        .is_some_and(|(m, p, _)| m < MIN_BODY || p.iter().any(|v| *v < MIN_BODY));
                if !(unphysical || too_small) {
                    return None;
                }
                let mut mass = b.mass;
                let mut placeholder = b.principal;
                if too_small {
                    mass = mass.max(PLACEHOLDER_MASS);
                    for v in &mut placeholder {
                        *v = v.max(PLACEHOLDER_MOMENT);
                    }
                }
                let mut ev = placeholder;
                ev.sort_by(f64::total_cmp);
                if ev[0] + ev[1] < ev[2] {
                    let big = (0..3)
                        .max_by(|&x, &y| placeholder[x].total_cmp(&placeholder[y]))
                        .expect("three moments");
                    placeholder[big] = ev[0] + ev[1];
                }
                Some((i, mass, placeholder))
            })
            .collect()
    }

    /// Index of a joint by name.
    pub fn joint_index(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j.name == name)
    }

    /// Whether any joint has a drive train.
    pub fn has_drives(&self) -> bool {
        self.joints.iter().any(|j| j.drive.is_some())
    }

    /// The rotor inertia reflected to joint `k`, `Je N^2` (0 without a drive), kg m^2.
    pub fn reflected_rotor_inertia(&self, k: usize) -> f64 {
        self.joints[k]
            .drive
            .as_ref()
            .map_or(0.0, |d| d.rotor_inertia * d.gear_ratio * d.gear_ratio)
    }

    /// Total moving mass, kg.
    pub fn moving_mass(&self) -> f64 {
        self.bodies.iter().map(|b| b.mass).sum()
    }

    /// Checks that angles `q` lie within every joint's limits; the error names
    /// the joint, the value and the limits. `what` says what `q` is.
    pub fn check_limits(&self, q: &[f64], what: &str) -> Result<(), OutOfLimits> {
        self.check_limits_with(q, || what.to_owned())
    }

    /// As [`Robot::check_limits`], naming the configuration only when it is
    /// outside (so checking every sample of a run formats nothing).
    pub fn check_limits_with(
        &self,
        q: &[f64],
        what: impl FnOnce() -> String,
    ) -> Result<(), OutOfLimits> {
        for (j, &x) in self.joints.iter().zip(q) {
            if let Some((lo, hi)) = j.limits
                && !within_limits(lo, hi, x)
            {
                return Err(OutOfLimits {
                    what: what(),
                    joint: j.name.clone(),
                    value: x,
                    unit: j.kind.unit(),
                    lower: lo,
                    upper: hi,
                });
            }
        }
        Ok(())
    }
}

/// A joint coordinate outside the joint's limits.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error(
    "{what}: joint `{joint}` at {value} {unit} is outside its limits [{lower}, {upper}] (limits are checked, not enforced, in both engines)"
)]
pub struct OutOfLimits {
    /// Which configuration, e.g. "the trajectory's end" or "mujoco at t = 1 s".
    pub what: String,
    /// The joint.
    pub joint: String,
    /// Its coordinate, rad or m.
    pub value: f64,
    /// The coordinate's unit.
    pub unit: &'static str,
    /// Lower limit.
    pub lower: f64,
    /// Upper limit.
    pub upper: f64,
}

/// Whether `x` lies within `[lo, hi]`, with a slack of 1e-9 of the range
/// (at least 1e-9 in the coordinate's unit) for round-off at a limit.
fn within_limits(lo: f64, hi: f64, x: f64) -> bool {
    let slack = 1e-9 * (hi - lo).abs().max(1.0);
    x >= lo - slack && x <= hi + slack
}

/// The parallel-axis term of a unit mass at offset `d`: `|d|^2 I - d d^T`.
fn parallel_axis(d: Vector3<f64>) -> Matrix3<f64> {
    Matrix3::identity() * d.norm_squared() - d * d.transpose()
}

/// The triangle inequality of sorted principal moments, `A + B >= C`, with
/// a relative slack of 1e-12 for round-off.
fn triangle_holds(ev: [f64; 3]) -> bool {
    ev[0] + ev[1] >= ev[2] * (1.0 - 1e-12)
}

fn rpy_matrix(rpy: [f64; 3]) -> Matrix3<f64> {
    Rotation3::from_euler_angles(rpy[0], rpy[1], rpy[2]).into_inner()
}

/// Principal moments and axes of a symmetric tensor; a diagonal one keeps
/// its values exactly (no eigen-solver round-off).
pub fn principal_of(tensor: &Matrix3<f64>) -> ([f64; 3], Matrix3<f64>) {
    let off = [tensor[(0, 1)], tensor[(0, 2)], tensor[(1, 2)]];
    if off.iter().all(|x| *x == 0.0) {
        return (
            [tensor[(0, 0)], tensor[(1, 1)], tensor[(2, 2)]],
            Matrix3::identity(),
        );
    }
    let eig = tensor.symmetric_eigen();
    let mut v = eig.eigenvectors;
    if v.determinant() < 0.0 {
        v.column_mut(2).neg_mut();
    }
    (
        [eig.eigenvalues[0], eig.eigenvalues[1], eig.eigenvalues[2]],
        v,
    )
}

/// A link's mass properties as the file gives them.
struct RawInertial {
    mass: f64,
    /// Centre of mass in the link frame, m.
    com: Vector3<f64>,
    /// Tensor about the centre of mass in the link frame, kg m^2.
    inertia: Matrix3<f64>,
    /// The moments and axes where the file's tensor is diagonal in its
    /// inertial frame (kept exactly).
    diagonal_in: Option<([f64; 3], Matrix3<f64>)>,
}

/// The smallest mass (kg) and principal moment (kg m^2) of a body: MuJoCo's
/// compiler refuses a moving body below `mjMINVAL` (1e-15), so a welded
/// link below it is merged into its parent instead.
const MIN_BODY: f64 = 1e-15;

/// The principal moment, kg m^2, an MJCF carries in place of a moving
/// body's below `mjMINVAL` (1e-15; [`Robot::mujoco_placeholders`]): any value
/// MuJoCo's compiler accepts would do, as the published one is written
/// into the compiled model before it runs.
pub const PLACEHOLDER_MOMENT: f64 = 1e-10;

/// The mass, kg, an MJCF carries in place of a massless moving body's (as
/// [`PLACEHOLDER_MOMENT`]).
pub const PLACEHOLDER_MASS: f64 = 1e-10;

struct Inertial {
    mass: f64,
    com: Vector3<f64>,
    inertia: Matrix3<f64>,
    principal: [f64; 3],
    axes: Matrix3<f64>,
}

struct Reader<'a> {
    path: &'a Path,
}

impl Reader<'_> {
    fn err(&self, element: String, message: impl Into<String>) -> RobotError {
        RobotError::Element {
            path: self.path.to_owned(),
            element,
            message: message.into(),
        }
    }

    fn finite(&self, element: &str, what: &str, v: &[f64]) -> Result<(), RobotError> {
        if v.iter().all(|x| x.is_finite()) {
            Ok(())
        } else {
            Err(self.err(
                element.to_owned(),
                format!("{what} must be finite, got {v:?}"),
            ))
        }
    }

    fn read(&self, urdf: &urdf_rs::Robot) -> Result<Robot, RobotError> {
        let links: HashMap<&str, &urdf_rs::Link> =
            urdf.links.iter().map(|l| (l.name.as_str(), l)).collect();
        if links.len() != urdf.links.len() {
            let mut seen = HashSet::new();
            let dup = urdf
                .links
                .iter()
                .find(|l| !seen.insert(l.name.as_str()))
                .map_or("", |l| l.name.as_str());
            return Err(self.err(format!("link \"{dup}\""), "a second link has this name"));
        }
        let mut children: HashMap<&str, Vec<&urdf_rs::Joint>> = HashMap::new();
        let mut has_parent = HashSet::new();
        let mut names = HashSet::new();
        for j in &urdf.joints {
            let el = format!("joint \"{}\"", j.name);
            if !names.insert(j.name.as_str()) {
                return Err(self.err(el, "a second joint has this name"));
            }
            for (role, link) in [("parent", &j.parent.link), ("child", &j.child.link)] {
                if !links.contains_key(link.as_str()) {
                    return Err(self.err(el, format!("{role} link \"{link}\" does not exist")));
                }
            }
            if !has_parent.insert(j.child.link.as_str()) {
                return Err(self.err(
                    el,
                    format!("link \"{}\" has two parent joints", j.child.link),
                ));
            }
            match j.joint_type {
                urdf_rs::JointType::Floating | urdf_rs::JointType::Planar => {
                    return Err(self.err(
                        el,
                        format!(
                            "type {:?} is not supported: armbond models fixed-base robots with revolute, continuous, prismatic and fixed joints",
                            j.joint_type
                        ),
                    ));
                }
                urdf_rs::JointType::Spherical => {
                    return Err(self.err(el, "type spherical is not supported"));
                }
                _ => {}
            }
            children.entry(j.parent.link.as_str()).or_default().push(j);
        }
        let roots: Vec<&str> = urdf
            .links
            .iter()
            .map(|l| l.name.as_str())
            .filter(|n| !has_parent.contains(n))
            .collect();
        let root = match roots.as_slice() {
            [root] => *root,
            [] if urdf.links.is_empty() => {
                return Err(self.err(
                    "robot".into(),
                    "has no <link>: a URDF robot needs at least one link, and a moving joint to verify",
                ));
            }
            [] => return Err(self.err("robot".into(), "the joints form a loop: no root link")),
            many => {
                let shown: Vec<&str> = many.iter().take(5).copied().collect();
                return Err(self.err(
                    "robot".into(),
                    format!(
                        "{} root links ({}{}): a robot has one base link",
                        many.len(),
                        shown.join(", "),
                        if many.len() > 5 { ", ..." } else { "" }
                    ),
                ));
            }
        };
        let mut robot = Robot {
            name: urdf.name.clone(),
            source: self.path.to_owned(),
            bodies: vec![],
            joints: vec![],
            followers: vec![],
            notes: vec![],
        };
        // Mimic joints met on the way, resolved to their leaders after it.
        let mut mimics: Vec<&urdf_rs::Mimic> = Vec::new();
        // Moving bodies whose own inertia is degenerate, with the error
        // their own inertia gives: checked with what is welded to them.
        let mut degenerate: Vec<(usize, RobotError)> = Vec::new();
        // Independent joints that move no mass, with the error they give
        // where something mimics them.
        let mut massless: Vec<(String, RobotError)> = Vec::new();
        // Depth first from the root, iteratively (no recursion on user input).
        // Each entry: the joint, the body index it hangs from (None: the
        // world), the offset from that body's frame to the joint's parent
        // link frame (links welded to the world or dropped fold into it),
        // and the depth.
        type Entry<'j> = (
            &'j urdf_rs::Joint,
            Option<usize>,
            Matrix3<f64>,
            Vector3<f64>,
            usize,
        );
        let mut stack: Vec<Entry<'_>> = children
            .get(root)
            .into_iter()
            .flatten()
            .rev()
            .map(|j| (*j, None, Matrix3::identity(), Vector3::zeros(), 1))
            .collect();
        while let Some((j, parent, off_r, off_p, depth)) = stack.pop() {
            if depth > MAX_TREE_DEPTH {
                return Err(self.err(
                    format!("joint \"{}\"", j.name),
                    format!("the tree is deeper than {MAX_TREE_DEPTH} joints"),
                ));
            }
            let el = format!("joint \"{}\"", j.name);
            self.finite(&el, "origin xyz", &j.origin.xyz.0)?;
            self.finite(&el, "origin rpy", &j.origin.rpy.0)?;
            let link = links[j.child.link.as_str()];
            let lel = format!("link \"{}\"", link.name);
            let r_j = off_r * rpy_matrix(j.origin.rpy.0);
            let p_j = off_p + off_r * Vector3::from(j.origin.xyz.0);
            let fixed = j.joint_type == urdf_rs::JointType::Fixed;
            let raw = self.raw_inertial(&lel, link)?;
            let checked = self.validated(&lel, &raw);
            // A welded link is folded into the body it hangs from (its
            // children then hang from that body, offset by its pose): a
            // link welded to the world, or without mass, as a frame; one
            // whose inertia is not a rigid body's (a camera or a foot frame
            // published with zero, tiny or inconsistent values), or below
            // what MuJoCo accepts, with its mass and inertia added to that
            // body's, as MuJoCo's fusestatic and Pinocchio do, and a note.
            let fold = fixed
                && match (parent, &checked) {
                    (None, _) => true,
                    (Some(_), _) if raw.mass == 0.0 && raw.inertia == Matrix3::zeros() => true,
                    (Some(b), Err(why)) => {
                        self.merge(&mut robot, b, &raw, r_j, p_j, &lel)?;
                        robot.notes.push(format!(
                            "{lel}, welded to \"{}\", has mass properties no rigid body has ({}): its mass ({:e} kg) and inertia are added to that link's",
                            robot.bodies[b].name,
                            match why {
                                RobotError::Element { message, .. } => message.clone(),
                                other => other.to_string(),
                            },
                            raw.mass
                        ));
                        true
                    }
                    (Some(b), Ok(i))
                        if i.mass < MIN_BODY || i.principal.iter().any(|v| *v < MIN_BODY) =>
                    {
                        self.merge(&mut robot, b, &raw, r_j, p_j, &lel)?;
                        robot.notes.push(format!(
                            "{lel}, welded to \"{}\", has mass {:e} kg and principal moments {:?} kg m^2, below the {MIN_BODY:e} MuJoCo accepts for a body: they are added to that link's",
                            robot.bodies[b].name, i.mass, i.principal
                        ));
                        true
                    }
                    (Some(_), Ok(_)) => false,
                };
            if fold {
                for c in children.get(link.name.as_str()).into_iter().flatten().rev() {
                    stack.push((*c, parent, r_j, p_j, depth + 1));
                }
                continue;
            }
            // A moving link whose own inertia is a point mass's or a rod's
            // (a principal moment of zero, or below what MuJoCo resolves)
            // is physics when what is welded to it makes the whole a rigid
            // body: kept, and checked as that whole once every link is read.
            let checked = match checked {
                Err(e) if !fixed => match self.point_or_rod(&raw) {
                    Some(i) => {
                        degenerate.push((robot.bodies.len(), e));
                        Ok(i)
                    }
                    None => Err(e),
                },
                other => other,
            };
            let Inertial {
                mass,
                com,
                inertia,
                principal,
                axes,
            } = checked?;
            let joint = if fixed {
                if j.mimic.is_some() {
                    robot.notes.push(format!(
                        "{el} is fixed: its <mimic> says nothing and is ignored"
                    ));
                }
                None
            } else {
                Some(self.joint(j, robot.bodies.len())?)
            };
            if joint.is_some() && mass == 0.0 && !self.subtree_has_mass(link, &children, &links) {
                // A mimic joint that moves no mass (a hand's finger
                // frames) has no dynamics and no degree of freedom:
                // dropped with its links, as a massless frame is.
                if let Some(m) = j
                    .mimic
                    .as_ref()
                    .filter(|m| names.contains(m.joint.as_str()))
                {
                    robot.notes.push(format!(
                        "{el} (mimics \"{}\") moves no mass: it and the links it carries are dropped",
                        m.joint
                    ));
                    continue;
                }
                // An independent joint that moves no mass is kept for now:
                // the joints that mimic it may (then it is refused), or
                // none does, and it is welded at its rest once they are
                // resolved.
                massless.push((
                    j.name.clone(),
                    self.err(
                        lel,
                        format!(
                            "is moved by joint \"{}\" but has no inertial data (mass 0), nor has anything welded to it: the joint would move nothing",
                            j.name
                        ),
                    ),
                ));
            }
            // A <mimic> naming no joint of the file (a prefix left off in
            // a mirrored hand) follows nothing: the joint is independent,
            // as MuJoCo's URDF import and Pinocchio's default read it.
            let mimic = match &j.mimic {
                Some(m) if !names.contains(m.joint.as_str()) => {
                    robot.notes.push(format!(
                        "{el}: <mimic joint=\"{}\"> names no joint of the file, so it follows nothing: read as an independent joint (MuJoCo's URDF import and Pinocchio's default ignore <mimic> too)",
                        m.joint
                    ));
                    None
                }
                other => other.as_ref(),
            };
            let (mut joint_index, mut follower) = (None, None);
            match (joint, mimic) {
                (None, _) => {}
                (Some(jt), None) => {
                    joint_index = Some(robot.joints.len());
                    robot.joints.push(jt);
                }
                (Some(jt), Some(m)) => {
                    follower = Some(robot.followers.len());
                    mimics.push(m);
                    // The leader is resolved once every joint is read.
                    robot.followers.push(Follower {
                        joint: jt,
                        leader: usize::MAX,
                        multiplier: 1.0,
                        offset: 0.0,
                    });
                }
            }
            let visuals = link
                .visual
                .iter()
                .filter_map(|v| {
                    let shape = match &v.geometry {
                        urdf_rs::Geometry::Box { size } => Shape::Box(size.0),
                        urdf_rs::Geometry::Cylinder { radius, length } => {
                            Shape::Cylinder(*radius, *length)
                        }
                        urdf_rs::Geometry::Capsule { radius, length } => {
                            Shape::Capsule(*radius, *length)
                        }
                        urdf_rs::Geometry::Sphere { radius } => Shape::Sphere(*radius),
                        urdf_rs::Geometry::Mesh { .. } => return None,
                    };
                    Some(Visual {
                        origin: Vector3::from(v.origin.xyz.0),
                        rpy: v.origin.rpy.0,
                        shape,
                    })
                })
                .collect();
            robot.bodies.push(Body {
                name: link.name.clone(),
                parent,
                joint: joint_index,
                origin: p_j,
                rotation: r_j,
                mass,
                com,
                inertia,
                principal_axes: axes,
                principal,
                follower,
                visuals,
            });
            let me = robot.bodies.len() - 1;
            for c in children.get(link.name.as_str()).into_iter().flatten().rev() {
                stack.push((
                    *c,
                    Some(me),
                    Matrix3::identity(),
                    Vector3::zeros(),
                    depth + 1,
                ));
            }
        }
        let fixed: HashSet<&str> = urdf
            .joints
            .iter()
            .filter(|j| j.joint_type == urdf_rs::JointType::Fixed)
            .map(|j| j.name.as_str())
            .collect();
        self.resolve_mimics(&mut robot, &mimics, &fixed)?;
        // A joint that moves no mass and that nothing mimics (a hand whose
        // finger frames were dropped) has no dynamics: welded at its rest.
        for (name, err) in massless {
            let k = robot.joint_index(&name).expect("kept");
            if robot.followers.iter().any(|f| f.leader == k) || robot.joints.len() == 1 {
                return Err(err);
            }
            robot.notes.push(format!(
                "joint \"{name}\" moves no mass (its links and the joints that mimic it carry none): it is welded at its rest"
            ));
            robot.lock(&name, None)?;
        }
        self.check_composites(&mut robot, degenerate)?;
        if robot.joints.is_empty() {
            return Err(self.err(
                "robot".into(),
                "has no moving joint (revolute, continuous or prismatic) that moves a mass",
            ));
        }
        // A URDF does not say whether its base floats. An arm hangs one
        // chain from it; several limbs from one root are a legged robot's or
        // a humanoid's (or a dual arm's): say that the base is fixed.
        let limbs = robot
            .bodies
            .iter()
            .filter(|b| b.parent.is_none() && b.joint.is_some())
            .count();
        for b in 0..robot.bodies.len() {
            let body = &robot.bodies[b];
            let mut ev = body.principal;
            ev.sort_by(f64::total_cmp);
            if !(body.mass > 0.0 && ev[0] > 0.0 && !triangle_holds(ev)) {
                continue;
            }
            robot.notes.push(format!(
                "link \"{}\" has principal moments {ev:?} kg m^2, which break the triangle inequality A + B >= C by {:.3} % of C: no real body has them (a data error in the file; as published, the mass matrix is still positive definite). Verified as published in both engines: MuJoCo's compiler refuses such a body, so its MJCF carries C lowered to A + B and the published moments are written into the compiled model (mjModel.body_inertia, then mj_setConst)",
                body.name,
                100.0 * (ev[2] - ev[0] - ev[1]) / ev[2]
            ));
        }
        if limbs > 1 {
            robot.notes.push(format!(
                "{limbs} limbs hang from the root link \"{root}\": it is fixed to the world (a URDF does not say whether a base floats), so a legged robot's or a humanoid's limbs are verified as Pinocchio's fixed-base model has them"
            ));
        }
        Ok(robot)
    }

    /// A moving link's mass properties when its own inertia is a point
    /// mass's or a rod's: positive mass, principal moments below
    /// [`MIN_BODY`] (what MuJoCo resolves) taken as zero, none negative
    /// beyond that, the triangle inequality holding. `None` for anything
    /// else (a tensor no body has, whatever is welded to it).
    fn point_or_rod(&self, raw: &RawInertial) -> Option<Inertial> {
        if raw.mass <= 0.0 {
            return None;
        }
        let (mut principal, axes) = raw
            .diagonal_in
            .unwrap_or_else(|| principal_of(&raw.inertia));
        for v in &mut principal {
            if v.abs() < MIN_BODY {
                *v = 0.0;
            }
        }
        let mut ev = principal;
        ev.sort_by(f64::total_cmp);
        if ev[0] < 0.0 || !triangle_holds(ev) {
            return None;
        }
        let inertia = axes * Matrix3::from_diagonal(&Vector3::from(principal)) * axes.transpose();
        Some(Inertial {
            mass: raw.mass,
            com: raw.com,
            inertia,
            principal,
            axes,
        })
    }

    /// Checks each moving body whose own inertia is degenerate together
    /// with the bodies welded to it (as MuJoCo checks a moving body with its
    /// welded descendants): their sum about its centre of mass must be a
    /// rigid body's, or the body's own error is returned, extended by that.
    /// A note names each body accepted this way. O(bodies), and once
    /// `O(bodies x joints)` for the joints' inertia at rest where a body
    /// stays a point mass or a rod.
    fn check_composites(
        &self,
        robot: &mut Robot,
        degenerate: Vec<(usize, RobotError)>,
    ) -> Result<(), RobotError> {
        if degenerate.is_empty() {
            return Ok(());
        }
        let composites = robot.weld_composites();
        // Each joint's inertia at rest, computed once if a body needs it.
        let mut at_rest: Option<Vec<f64>> = None;
        for (b, own) in degenerate {
            let (_, principal, welded) = composites[b].expect("a moving body");
            let name = robot.bodies[b].name.clone();
            if self.rigid(&format!("link \"{name}\""), principal).is_err()
                || principal.iter().any(|v| *v < MIN_BODY)
            {
                // A point mass or a rod that stays one with what is welded
                // to it: physics, when its joint moves some inertia (the
                // bodies further out). MuJoCo's compiler refuses it, so the
                // MJCF carries a placeholder ([`Robot::mujoco_placeholders`]).
                let k = robot.bodies[b]
                    .joint
                    .or_else(|| robot.bodies[b].follower.map(|f| robot.followers[f].leader));
                let moved = k.map_or(0.0, |k| {
                    at_rest.get_or_insert_with(|| {
                        let q: Vec<f64> = robot.joints.iter().map(Joint::rest).collect();
                        robot.mass_matrix_diagonal(&q)
                    })[k]
                });
                if moved.is_nan() || moved <= MIN_BODY {
                    return Err(match own {
                        RobotError::Element {
                            path,
                            element,
                            message,
                        } => RobotError::Element {
                            path,
                            element,
                            message: format!(
                                "{message}, and with what is welded to it ({welded} link(s)) it is still not a rigid body (principal moments {principal:?}), and its joint moves no inertia about its axis at rest ({moved:e} kg m^2): the joint has no dynamics"
                            ),
                        },
                        other => other,
                    });
                }
                robot.notes.push(format!(
                    "link \"{name}\" has the inertia of a point mass or a rod (principal moments {:?} kg m^2), and with the {welded} link(s) welded to it still no rigid body's: physics all the same (its joint moves {moved:.3e} kg m^2 at rest). MuJoCo's compiler refuses such a moving body, so its MJCF carries {PLACEHOLDER_MOMENT:e} kg m^2 for each moment below {MIN_BODY:e}, and the published ones are written into the compiled model",
                    robot.bodies[b].principal,
                ));
                continue;
            }
            robot.notes.push(format!(
                "link \"{name}\" has the inertia of a point mass or a rod (principal moments {:?} kg m^2); with the {welded} link(s) welded to it, it is a rigid body (principal moments {principal:?}), as MuJoCo checks a moving body",
                robot.bodies[b].principal,
            ));
        }
        Ok(())
    }

    /// Resolves each follower's `<mimic joint multiplier offset>` to an
    /// independent leader, composing a chain of mimics (`a` mimics `b`,
    /// which mimics `c`: `a = m_a (m_b c + o_b) + o_a`), and narrows each
    /// leader's limits (and speed limit) to what keeps its followers within
    /// theirs, with a note. A leader that is fixed (`fixed` names the
    /// file's fixed joints), was dropped, or closes a loop of mimics is an
    /// error naming both joints; one the file does not have was ignored
    /// while reading, with a note. O(followers x
    /// chain length), the chain at most the number of followers.
    fn resolve_mimics(
        &self,
        robot: &mut Robot,
        mimics: &[&urdf_rs::Mimic],
        fixed: &HashSet<&str>,
    ) -> Result<(), RobotError> {
        let follower_of: HashMap<&str, usize> = robot
            .followers
            .iter()
            .enumerate()
            .map(|(f, x)| (x.joint.name.as_str(), f))
            .collect();
        let mut resolved = Vec::with_capacity(mimics.len());
        for (f, m) in mimics.iter().enumerate() {
            let name = &robot.followers[f].joint.name;
            let el = format!("joint \"{name}\"");
            let (mut mult, mut off) = (m.multiplier.unwrap_or(1.0), m.offset.unwrap_or(0.0));
            self.finite(&el, "mimic multiplier and offset", &[mult, off])?;
            if mult == 0.0 {
                return Err(self.err(
                    el,
                    "<mimic multiplier=\"0\"> holds the joint still: make it a fixed joint",
                ));
            }
            let mut target: &str = &m.joint;
            let mut steps = 0;
            let leader = loop {
                if let Some(k) = robot.joint_index(target) {
                    break k;
                }
                let Some(&g) = follower_of.get(target) else {
                    // Every name is a joint of the file (a <mimic> naming
                    // none was made independent while reading).
                    let why = if fixed.contains(target) {
                        "that joint is fixed, and a fixed joint moves nothing to follow (make this joint fixed too, or name the joint it moves with)"
                    } else {
                        "that joint moves no mass and was dropped (its note says so), so there is nothing to follow"
                    };
                    return Err(self.err(el, format!("<mimic joint=\"{target}\">: {why}")));
                };
                steps += 1;
                if steps > mimics.len() {
                    return Err(self.err(
                        el,
                        format!(
                            "<mimic joint=\"{}\">: the mimic joints form a loop",
                            m.joint
                        ),
                    ));
                }
                let next = mimics[g];
                let (m2, o2) = (next.multiplier.unwrap_or(1.0), next.offset.unwrap_or(0.0));
                if !(m2.is_finite() && o2.is_finite()) || m2 == 0.0 {
                    // Reported when that joint itself is resolved.
                    return Err(self.err(
                        format!("joint \"{target}\""),
                        "its <mimic> multiplier must be finite and not 0, and its offset finite",
                    ));
                }
                off += mult * o2;
                mult *= m2;
                target = &next.joint;
            };
            resolved.push((leader, mult, off));
        }
        for (f, (leader, mult, off)) in resolved.into_iter().enumerate() {
            let x = &mut robot.followers[f];
            x.leader = leader;
            x.multiplier = mult;
            x.offset = off;
            let (fname, flimits, fvel) = (x.joint.name.clone(), x.joint.limits, x.joint.velocity);
            let l = &mut robot.joints[leader];
            if let Some((lo, hi)) = flimits {
                let (a, b) = ((lo - off) / mult, (hi - off) / mult);
                let (a, b) = (a.min(b), a.max(b));
                let narrowed = match l.limits {
                    None => (a, b),
                    Some((llo, lhi)) => (llo.max(a), lhi.min(b)),
                };
                if narrowed.0 > narrowed.1 {
                    return Err(self.err(
                        format!("joint \"{fname}\""),
                        format!(
                            "mimics joint \"{}\" (q = {mult} q_leader + {off}), but no position of the leader within its limits {:?} keeps it within its own [{lo}, {hi}]",
                            l.name,
                            l.limits
                        ),
                    ));
                }
                if l.limits != Some(narrowed) {
                    robot.notes.push(format!(
                        "joint \"{}\"'s range is narrowed to [{}, {}] {} so that joint \"{fname}\", which mimics it, stays within its limits [{lo}, {hi}]",
                        l.name,
                        narrowed.0,
                        narrowed.1,
                        l.kind.unit()
                    ));
                    l.limits = Some(narrowed);
                }
            }
            if let Some(v) = fvel {
                let v = v / mult.abs();
                if l.velocity.is_none_or(|lv| v < lv) {
                    l.velocity = Some(v);
                }
            }
        }
        Ok(())
    }

    fn subtree_has_mass(
        &self,
        link: &urdf_rs::Link,
        children: &HashMap<&str, Vec<&urdf_rs::Joint>>,
        links: &HashMap<&str, &urdf_rs::Link>,
    ) -> bool {
        let mut stack = vec![link.name.as_str()];
        let mut guard = 0usize;
        while let Some(l) = stack.pop() {
            guard += 1;
            if guard > links.len() {
                return false;
            }
            if links[l].inertial.mass.value > 0.0 {
                return true;
            }
            for c in children.get(l).into_iter().flatten() {
                stack.push(c.child.link.as_str());
            }
        }
        false
    }

    /// Mass, centre of mass and inertia tensor (link frame, about the
    /// centre of mass) of a link as the file gives them: finite, mass not
    /// negative; nothing else checked.
    fn raw_inertial(&self, el: &str, link: &urdf_rs::Link) -> Result<RawInertial, RobotError> {
        let inertial = &link.inertial;
        let mass = inertial.mass.value;
        let i = &inertial.inertia;
        self.finite(el, "mass", &[mass])?;
        self.finite(el, "inertia", &[i.ixx, i.ixy, i.ixz, i.iyy, i.iyz, i.izz])?;
        self.finite(el, "inertial origin xyz", &inertial.origin.xyz.0)?;
        self.finite(el, "inertial origin rpy", &inertial.origin.rpy.0)?;
        if mass < 0.0 {
            return Err(self.err(el.to_owned(), format!("mass must be >= 0, got {mass}")));
        }
        let tensor = Matrix3::new(
            i.ixx, i.ixy, i.ixz, i.ixy, i.iyy, i.iyz, i.ixz, i.iyz, i.izz,
        );
        let r = rpy_matrix(inertial.origin.rpy.0);
        let inertia = if inertial.origin.rpy.0 == [0.0; 3] {
            tensor
        } else {
            r * tensor * r.transpose()
        };
        Ok(RawInertial {
            mass,
            com: Vector3::from(inertial.origin.xyz.0),
            inertia,
            diagonal_in: (i.ixy == 0.0 && i.ixz == 0.0 && i.iyz == 0.0)
                .then_some(([i.ixx, i.iyy, i.izz], r)),
        })
    }

    /// A link's mass properties checked as a rigid body's: no rotational
    /// inertia without mass, the tensor positive definite and its
    /// principal moments obeying the triangle inequality.
    fn validated(&self, el: &str, raw: &RawInertial) -> Result<Inertial, RobotError> {
        if raw.mass == 0.0 {
            if raw.inertia.iter().any(|x| *x != 0.0) {
                return Err(self.err(el.to_owned(), "has rotational inertia but no mass"));
            }
            return Ok(Inertial {
                mass: 0.0,
                com: Vector3::zeros(),
                inertia: Matrix3::zeros(),
                principal: [0.0; 3],
                axes: Matrix3::identity(),
            });
        }
        // A tensor diagonal in its inertial frame keeps its values and that
        // frame as principal axes exactly; otherwise diagonalise.
        let (principal, axes) = raw
            .diagonal_in
            .unwrap_or_else(|| principal_of(&raw.inertia));
        self.rigid(el, principal)?;
        Ok(Inertial {
            mass: raw.mass,
            com: raw.com,
            inertia: raw.inertia,
            principal,
            axes,
        })
    }

    /// Principal moments a rigid body can have: positive. The triangle
    /// inequality (each at most the sum of the other two), which every real
    /// body obeys, is not required here: published URDFs break it (data
    /// errors), the dynamics of both engines are defined without it, and
    /// the reader notes each such body once the robot
    /// is read.
    fn rigid(&self, el: &str, principal: [f64; 3]) -> Result<(), RobotError> {
        let mut ev = principal;
        ev.sort_by(f64::total_cmp);
        if ev[0] <= 0.0 {
            return Err(self.err(
                el.to_owned(),
                format!("inertia is not positive definite (principal moments {ev:?})"),
            ));
        }
        Ok(())
    }

    /// Adds a welded link's mass properties `raw` (its frame at rotation
    /// `r` and position `p` in body `b`'s frame) to body `b`: masses add,
    /// centres of mass average, tensors move to the new centre by the
    /// parallel-axis theorem and add. The sum is checked as a rigid body's,
    /// naming both links where it is not one. O(1).
    fn merge(
        &self,
        robot: &mut Robot,
        b: usize,
        raw: &RawInertial,
        r: Matrix3<f64>,
        p: Vector3<f64>,
        el: &str,
    ) -> Result<(), RobotError> {
        let body = &mut robot.bodies[b];
        let (m1, c1) = (body.mass, body.com);
        let (m2, c2) = (raw.mass, p + r * raw.com);
        let i2 = r * raw.inertia * r.transpose();
        let m = m1 + m2;
        let c = if m > 0.0 { (c1 * m1 + c2 * m2) / m } else { c1 };
        let inertia = body.inertia + parallel_axis(c1 - c) * m1 + i2 + parallel_axis(c2 - c) * m2;
        let (principal, axes) = principal_of(&inertia);
        let name = format!("link \"{}\" with {el} welded to it", body.name);
        self.rigid(&name, principal)?;
        body.mass = m;
        body.com = c;
        body.inertia = inertia;
        body.principal = principal;
        body.principal_axes = axes;
        Ok(())
    }

    fn joint(&self, j: &urdf_rs::Joint, body: usize) -> Result<Joint, RobotError> {
        let el = format!("joint \"{}\"", j.name);
        let kind = match j.joint_type {
            urdf_rs::JointType::Revolute => JointKind::Revolute,
            urdf_rs::JointType::Continuous => JointKind::Continuous,
            urdf_rs::JointType::Prismatic => JointKind::Prismatic,
            ref t => return Err(self.err(el, format!("type {t:?} is not supported"))),
        };
        let a = Vector3::from(j.axis.xyz.0);
        self.finite(&el, "axis", &j.axis.xyz.0)?;
        let n = a.norm();
        if n <= 1e-12 {
            return Err(self.err(el, "axis must be a non-zero vector"));
        }
        let (damping, friction) = j
            .dynamics
            .as_ref()
            .map_or((0.0, 0.0), |d| (d.damping, d.friction));
        if !(damping.is_finite() && damping >= 0.0) {
            return Err(self.err(
                el,
                format!("damping must be finite and >= 0, got {damping}"),
            ));
        }
        if !(friction.is_finite() && friction >= 0.0) {
            return Err(self.err(
                el,
                format!("friction must be finite and >= 0, got {friction}"),
            ));
        }
        let friction = (friction > 0.0).then_some(Friction {
            force: friction,
            speed: FRICTION_SMOOTHING_SPEED,
        });
        let l = &j.limit;
        let limits = match kind {
            JointKind::Continuous => None,
            _ => {
                let (lo, hi) = (l.lower, l.upper);
                if !(lo.is_finite() && hi.is_finite()) || lo > hi {
                    return Err(self.err(
                        el,
                        format!(
                            "limit lower {lo} and upper {hi} must be finite with lower <= upper"
                        ),
                    ));
                }
                // urdf-rs fills a missing <limit> with zeros: a joint that
                // cannot move at all is treated as unlimited rather than stuck.
                if lo == 0.0 && hi == 0.0 {
                    None
                } else {
                    Some((lo, hi))
                }
            }
        };
        let positive = |v: f64, what: &str| -> Result<Option<f64>, RobotError> {
            if v == 0.0 {
                Ok(None)
            } else if v.is_finite() && v > 0.0 {
                Ok(Some(v))
            } else {
                Err(self.err(el.clone(), format!("limit {what} must be > 0, got {v}")))
            }
        };
        Ok(Joint {
            name: j.name.clone(),
            kind,
            axis: a / n,
            body,
            damping,
            friction,
            limits,
            effort: positive(l.effort, "effort")?,
            velocity: positive(l.velocity, "velocity")?,
            drive: None,
        })
    }
}

/// The fixed-step scheme both engines use: the bond-graph engine's
/// [`FixedScheme`](crate::bondgraph::integrate::FixedScheme), named as
/// MuJoCo names its integrators.
pub use crate::bondgraph::integrate::FixedScheme as Integrator;

/// What a simulation of a robot needs beyond the robot: the same for both
/// engines.
#[derive(Debug, Clone, PartialEq)]
pub struct SimOptions {
    /// Model name in the MJCF.
    pub model_name: String,
    /// Fixed time step, s.
    pub timestep: f64,
    /// Integrator.
    pub integrator: Integrator,
    /// Gravity magnitude along world -z, m/s^2.
    pub gravity: f64,
    /// With [`Integrator::LinearlyImplicitEuler`]: the joints (indices into
    /// the robot's) whose own damping and Coulomb friction both engines
    /// take implicitly; empty otherwise (and that scheme is then the
    /// semi-implicit Euler with every joint's dissipation explicit).
    pub implicit: Vec<usize>,
}

/// The actuator name of a joint's drive or torque source in the MJCF:
/// `joint5` -> `motor5`, otherwise `<joint>_motor`.
pub fn actuator_name(joint: &str) -> String {
    match joint.strip_prefix("joint") {
        Some(rest) if !rest.is_empty() => format!("motor{rest}"),
        _ => format!("{joint}_motor"),
    }
}

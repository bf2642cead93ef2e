//! The whole 6-DOF picking arm: joints I to IV from `urdf/picking_arm_6dof.toml`
//! in front of the paper's joints V and VI from `urdf/picking_arm.toml`. It
//! becomes a URDF per load mode and a drive file like the two-joint arm,
//! and a scenario with the paper's motions of V and VI (I to IV held by
//! their loops) and one with all six joints moving.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use serde::Deserialize;

use super::motions::Motion;
use super::params::{ArmParams, LoadMode, ParamError, Quantity, Validator, parse_toml, read_toml};
use crate::harness::controller::{Controller, GravityCompensation, JointGains};
use crate::harness::scenario::{Scenario, ScenarioError, Setup};
use crate::harness::trajectory::{RampedMove, Trajectory};
use crate::robot::{Drive, DriveFile, Robot, RobotError};

/// The built-in file, compiled in as a fallback.
pub const BUILTIN_TOML: &str = include_str!("../../urdf/picking_arm_6dof.toml");
/// Its path in the repository.
pub const BUILTIN_PATH: &str = "urdf/picking_arm_6dof.toml";

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFile {
    model: RawModel,
    wrist: RawWrist,
    joint: Vec<RawJoint>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawModel {
    name: String,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawWrist {
    joint5_origin_xyz: Quantity<[f64; 3]>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawJoint {
    name: String,
    link: String,
    #[serde(rename = "type")]
    kind: String,
    origin_xyz: Quantity<[f64; 3]>,
    axis: Quantity<[f64; 3]>,
    limits: Option<Quantity<[f64; 2]>>,
    mass: Quantity<f64>,
    com: Quantity<[f64; 3]>,
    inertia: Quantity<[f64; 3]>,
    gear_ratio: Quantity<f64>,
    start: Quantity<f64>,
    stroke: Quantity<f64>,
}

/// One of joints I to IV and the link it moves, in SI units (rad).
#[derive(Debug, Clone, PartialEq)]
pub struct BaseJoint {
    /// Joint name.
    pub name: String,
    /// Link name.
    pub link: String,
    /// `continuous` or `revolute`.
    pub kind: String,
    /// Origin in the parent link's frame, m.
    pub origin_xyz: [f64; 3],
    /// Axis in the link frame.
    pub axis: [f64; 3],
    /// Limits, rad (revolute only).
    pub limits: Option<[f64; 2]>,
    /// Link mass, kg.
    pub mass: f64,
    /// Link centre of mass in its frame, m.
    pub com: [f64; 3],
    /// Principal inertias about the centre of mass along the link axes, kg m^2.
    pub inertia: [f64; 3],
    /// Gear ratio of its drive (Table 3's motor).
    pub gear_ratio: f64,
    /// Start angle, rad.
    pub start: f64,
    /// Stroke of the all-joints motion, rad.
    pub stroke: f64,
}

/// Joints I to IV of the whole arm.
#[derive(Debug, Clone, PartialEq)]
pub struct SixDofParams {
    /// Model name, used for file names.
    pub name: String,
    /// Where joint V sits on link 4, m.
    pub joint5_origin: [f64; 3],
    /// Joints I to IV, base first.
    pub joints: Vec<BaseJoint>,
}

impl SixDofParams {
    /// Loads and validates the file.
    pub fn load(path: &Path) -> Result<SixDofParams, ParamError> {
        Self::from_raw(read_toml(path)?, path)
    }

    /// The file a command reads when none is given:
    /// `urdf/picking_arm_6dof.toml` in the working directory if there is
    /// one, else the built-in copy (`None`).
    pub fn load_default() -> Result<(SixDofParams, Option<PathBuf>), ParamError> {
        let path = Path::new(BUILTIN_PATH);
        if path.is_file() {
            Ok((Self::load(path)?, Some(path.to_owned())))
        } else {
            Ok((Self::builtin(), None))
        }
    }

    /// The built-in joints I to IV.
    pub fn builtin() -> SixDofParams {
        Self::from_toml_str(BUILTIN_TOML, Path::new(BUILTIN_PATH))
            .expect("the built-in 6-DOF file is validated by the test suite")
    }

    /// Parses and validates; `path` names the file in errors.
    pub fn from_toml_str(text: &str, path: &Path) -> Result<SixDofParams, ParamError> {
        Self::from_raw(parse_toml(text, path)?, path)
    }

    fn from_raw(raw: RawFile, path: &Path) -> Result<SixDofParams, ParamError> {
        let v = Validator::new(path);
        let joint5_origin =
            v.vector("wrist.joint5_origin_xyz", &raw.wrist.joint5_origin_xyz, "m")?;
        if raw.joint.len() != 4 {
            return Err(v.err(
                "joint",
                format!(
                    "needs joints I to IV (4 entries), found {}",
                    raw.joint.len()
                ),
            ));
        }
        let mut joints = Vec::with_capacity(4);
        for (k, j) in raw.joint.iter().enumerate() {
            let f = |name: &str| format!("joint[{k}] ({}).{name}", j.name);
            let inertia = v.vector(&f("inertia"), &j.inertia, "kg m^2")?;
            if inertia.iter().any(|x| *x <= 0.0) {
                return Err(v.err(&f("inertia"), "every principal inertia must be > 0"));
            }
            let limits = match (&j.limits, j.kind.as_str()) {
                (Some(l), "revolute") => {
                    let [lo, hi] = l.value.map(|x| Quantity {
                        value: x,
                        unit: l.unit.clone(),
                        source: l.source.clone(),
                    });
                    let s = [v.angle(&f("limits"), &lo)?, v.angle(&f("limits"), &hi)?];
                    if s[0] >= s[1] {
                        return Err(
                            v.err(&f("limits"), format!("lower {} >= upper {}", s[0], s[1]))
                        );
                    }
                    Some(s)
                }
                (None, "continuous") => None,
                (_, "revolute") => return Err(v.err(&f("limits"), "a revolute joint needs limits")),
                (Some(_), "continuous") => {
                    return Err(v.err(&f("limits"), "a continuous joint has no limits"));
                }
                (_, other) => {
                    return Err(v.err(
                        &f("type"),
                        format!("must be \"continuous\" or \"revolute\", got \"{other}\""),
                    ));
                }
            };
            joints.push(BaseJoint {
                name: j.name.clone(),
                link: j.link.clone(),
                kind: j.kind.clone(),
                origin_xyz: v.vector(&f("origin_xyz"), &j.origin_xyz, "m")?,
                axis: v.vector(&f("axis"), &j.axis, "1")?,
                limits,
                mass: v.positive(&f("mass"), &j.mass, "kg")?,
                com: v.vector(&f("com"), &j.com, "m")?,
                inertia,
                gear_ratio: v.positive(&f("gear_ratio"), &j.gear_ratio, "1")?,
                start: v.angle(&f("start"), &j.start)?,
                stroke: v.angle(&f("stroke"), &j.stroke)?,
            });
        }
        let name = super::params::model_name(&v, &raw.model.name)?;
        Ok(SixDofParams {
            name,
            joint5_origin,
            joints,
        })
    }
}

fn v3(v: [f64; 3]) -> String {
    format!("{} {} {}", v[0], v[1], v[2])
}

/// File name of the whole arm's URDF in a mode, e.g. `picking_arm_6dof_harvest.urdf`.
pub fn file_name(six: &SixDofParams, mode: LoadMode) -> String {
    format!("{}_{}.urdf", six.name, mode.name())
}

/// File name of the whole arm's drive file.
pub fn drives_file_name(six: &SixDofParams) -> String {
    format!("{}_drives.toml", six.name)
}

/// The URDF of the whole arm. With `held`, joints I to IV are written as
/// `fixed` at their start angles' zero pose (so the robot has joints V and
/// VI only: the two-joint model lifted by a constant offset).
pub fn generate(params: &ArmParams, six: &SixDofParams, mode: LoadMode, held: bool) -> String {
    let mut s = String::new();
    let _ = writeln!(s, r#"<?xml version="1.0"?>"#);
    let _ = writeln!(
        s,
        "<!-- Generated by `armbond urdf` from urdf/picking_arm.toml and urdf/picking_arm_6dof.toml; \
         do not edit. Load mode: {mode}.{} -->",
        if held { " Joints I to IV fixed." } else { "" }
    );
    let _ = writeln!(s, r#"<robot name="{}_{}">"#, six.name, mode.name());
    let _ = writeln!(s, r#"  <link name="base"/>"#);
    let mut parent = "base".to_owned();
    for j in &six.joints {
        let i = j.inertia;
        let _ = writeln!(
            s,
            r#"  <link name="{}">
    <inertial>
      <origin xyz="{}" rpy="0 0 0"/>
      <mass value="{}"/>
      <inertia ixx="{}" ixy="0" ixz="0" iyy="{}" iyz="0" izz="{}"/>
    </inertial>
  </link>"#,
            j.link,
            v3(j.com),
            j.mass,
            i[0],
            i[1],
            i[2]
        );
        let ty = if held { "fixed" } else { j.kind.as_str() };
        let limit = match (j.limits, held) {
            (Some([lo, hi]), false) => {
                format!("\n    <limit lower=\"{lo}\" upper=\"{hi}\" effort=\"0\" velocity=\"0\"/>")
            }
            _ => String::new(),
        };
        let _ = writeln!(
            s,
            r#"  <joint name="{}" type="{ty}">
    <parent link="{parent}"/>
    <child link="{}"/>
    <origin xyz="{}" rpy="0 0 0"/>
    <axis xyz="{}"/>{limit}
  </joint>"#,
            j.name,
            j.link,
            v3(j.origin_xyz),
            v3(j.axis)
        );
        parent = j.link.clone();
    }
    s.push_str(&super::urdf::links_v_vi(
        params,
        mode,
        &parent,
        six.joint5_origin,
    ));
    let _ = writeln!(s, "</robot>");
    s
}

/// The drive file of the whole arm: Table 3's motor on every joint, with
/// each joint's gear ratio.
pub fn drives(params: &ArmParams, six: &SixDofParams) -> DriveFile {
    let mut d = super::drives(params);
    let template = *d.joints.values().next().expect("joint V has a drive");
    for j in &six.joints {
        d.joints.insert(
            j.name.clone(),
            Drive {
                gear_ratio: j.gear_ratio,
                ..template
            },
        );
    }
    d.path = PathBuf::from(drives_file_name(six));
    d
}

/// The text of the whole arm's drive file.
pub fn drives_toml(params: &ArmParams, six: &SixDofParams) -> String {
    drives(params, six).to_toml(
        "Drive trains of the whole 6-DOF picking arm: the paper's Table 3 motor on every joint.\nGenerated by `armbond urdf` from urdf/picking_arm.toml and urdf/picking_arm_6dof.toml; do not edit.",
        &|joint, field| match (joint, field) {
            (_, "gear_ratio") => "assumption in the parameter files (gear_ratio)".to_owned(),
            (_, "supply_voltage") => "urdf/picking_arm.toml (motor.supply_voltage)".to_owned(),
            (_, f) => format!("paper Table 3 via urdf/picking_arm.toml (motor.{f})"),
        },
    )
}

/// The whole arm as a robot (with `held`: joints I to IV fixed, and only
/// V and VI driven).
pub fn robot(
    params: &ArmParams,
    six: &SixDofParams,
    mode: LoadMode,
    held: bool,
) -> Result<Robot, RobotError> {
    let drives = if held {
        super::drives(params)
    } else {
        drives(params, six)
    };
    Robot::from_urdf_str(
        &generate(params, six, mode, held),
        Path::new(&file_name(six, mode)),
        Some(&drives),
    )
}

/// The verification scenario of the whole arm in a mode. Motions: the
/// paper's `v`, `vi`, `both` with joints I to IV held at their start by
/// their loops, and `all`: joints I to IV through their strokes while V and
/// VI make the paper's `both`. Joints I to IV: gravity compensation plus
/// PD at the default bandwidth; V and VI: the paper's controller, as in the
/// two-joint model.
pub fn scenario(
    params: &ArmParams,
    six: &SixDofParams,
    mode: LoadMode,
    ctx: &crate::run::RunContext,
) -> Result<Scenario, ScenarioError> {
    let robot = robot(params, six, mode, false)?;
    let paper = |m: Motion| m.trajectory(params);
    let base = |moving: bool| -> Vec<RampedMove> {
        six.joints
            .iter()
            .map(|j| RampedMove {
                start: j.start,
                stroke: if moving { j.stroke } else { 0.0 },
                duration: params.motion.duration,
                ramp: params.motion.ramp,
            })
            .collect()
    };
    let with_base = |moving: bool, t: Trajectory| Trajectory {
        joints: base(moving).into_iter().chain(t.joints).collect(),
    };
    let motions = vec![
        ("v".to_owned(), with_base(false, paper(Motion::V))),
        ("vi".to_owned(), with_base(false, paper(Motion::Vi))),
        ("both".to_owned(), with_base(false, paper(Motion::Both))),
        ("all".to_owned(), with_base(true, paper(Motion::Both))),
    ];
    let q0 = motions[0].1.start();
    let generic = Controller::default_for(&robot, &q0, params.gravity);
    let paper_loops = super::controller(params);
    let n_base = six.joints.len();
    let joints: Vec<JointGains> = generic.joints[..n_base]
        .iter()
        .cloned()
        .chain(paper_loops.joints)
        .collect();
    let mut compensation = generic.gravity.expect("default_for compensates gravity");
    let mut per_torque = compensation.per_torque.clone();
    for p in per_torque.iter_mut().skip(n_base) {
        *p = 0.0;
    }
    compensation = GravityCompensation {
        robot: Arc::clone(&compensation.robot),
        gravity: compensation.gravity,
        per_torque,
    };
    let options = crate::robot::SimOptions {
        model_name: format!("{}_{}", six.name, mode.name()),
        ..super::sim_options(params, mode)
    };
    Scenario::new(
        Setup {
            name: format!("6dof-{}", mode.name()),
            trusted: robot.clone(),
            candidate: robot,
            options,
            controller: Controller {
                joints,
                gravity: Some(compensation),
            },
            motions,
            mujoco: Default::default(),
            motors: Default::default(),
        },
        ctx,
    )
}

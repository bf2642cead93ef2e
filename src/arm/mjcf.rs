//! URDF (read with urdf-rs) to MJCF, adding what URDF cannot carry: DC-motor
//! actuators with electrical dynamics, reflected rotor inertia (armature),
//! gravity, the time step, the integrator and the energy flag.
//!
//! The converter is general over serial and branched URDF trees of revolute,
//! continuous and fixed joints; the motors to add are given by joint name.

use std::collections::{HashMap, HashSet};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, UnitQuaternion};

use super::params::{ArmParams, Integrator};
use crate::mujoco::dc_motor::DcMotor;

/// An error converting a URDF, naming the file and the element.
#[derive(Debug, thiserror::Error)]
pub enum MjcfError {
    /// urdf-rs could not read or parse the file.
    #[error("cannot read URDF {path}: {message}")]
    Urdf {
        /// The file.
        path: PathBuf,
        /// urdf-rs's message.
        message: String,
    },
    /// An element of the URDF is missing, malformed or unsupported.
    #[error("URDF {path}: {element}: {message}")]
    Element {
        /// The file.
        path: PathBuf,
        /// The element, e.g. `link "rod6"` or `joint "joint5"`.
        element: String,
        /// What is wrong.
        message: String,
    },
}

/// One DC motor to attach to a joint.
#[derive(Debug, Clone, PartialEq)]
pub struct MotorSpec {
    /// Actuator name in the MJCF.
    pub name: String,
    /// The URDF joint it drives.
    pub joint: String,
    /// Motor constants.
    pub motor: DcMotor,
    /// Rotor inertia, kg m^2 (reflected to the joint as `Je N^2`).
    pub rotor_inertia: f64,
    /// Gear ratio N.
    pub gear_ratio: f64,
    /// Voltage limit: the control range is `[-limit, limit]`, V.
    pub voltage_limit: f64,
}

/// Everything the MJCF needs beyond the URDF.
#[derive(Debug, Clone, PartialEq)]
pub struct MjcfOptions {
    /// Model name in the MJCF.
    pub model_name: String,
    /// Time step, s.
    pub timestep: f64,
    /// Integrator.
    pub integrator: Integrator,
    /// Gravity magnitude along -z, m/s^2.
    pub gravity: f64,
    /// Motors, in actuator order.
    pub motors: Vec<MotorSpec>,
}

impl MjcfOptions {
    /// The options for the arm: one motor per joint, constants from the parameter file.
    pub fn for_arm(params: &ArmParams, model_name: &str) -> MjcfOptions {
        let m = &params.motor;
        let motor = DcMotor {
            inductance: m.inductance,
            resistance: m.resistance,
            back_emf_constant: m.back_emf_constant,
            torque_constant: m.torque_constant,
        };
        let motors = params
            .joints()
            .iter()
            .map(|(joint, j)| MotorSpec {
                name: motor_name(joint),
                joint: (*joint).to_owned(),
                motor,
                rotor_inertia: m.rotor_inertia,
                gear_ratio: j.gear_ratio,
                voltage_limit: m.supply_voltage,
            })
            .collect();
        MjcfOptions {
            model_name: model_name.to_owned(),
            timestep: params.simulation.timestep,
            integrator: params.simulation.integrator,
            gravity: params.gravity,
            motors,
        }
    }
}

/// The actuator name used for the motor of a joint: `joint5` -> `motor5`.
pub fn motor_name(joint: &str) -> String {
    match joint.strip_prefix("joint") {
        Some(rest) => format!("motor{rest}"),
        None => format!("{joint}_motor"),
    }
}

/// Reads a URDF file with urdf-rs and converts it.
pub fn convert_file(path: &Path, options: &MjcfOptions) -> Result<String, MjcfError> {
    let text = std::fs::read_to_string(path).map_err(|e| MjcfError::Urdf {
        path: path.to_owned(),
        message: e.to_string(),
    })?;
    convert_str(&text, path, options)
}

/// Converts URDF text; `path` names it in errors.
pub fn convert_str(text: &str, path: &Path, options: &MjcfOptions) -> Result<String, MjcfError> {
    let robot = urdf_rs::read_from_string(text).map_err(|e| MjcfError::Urdf {
        path: path.to_owned(),
        message: e.to_string(),
    })?;
    Converter { path, options }.convert(&robot)
}

struct Converter<'a> {
    path: &'a Path,
    options: &'a MjcfOptions,
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

fn fmt3(v: [f64; 3]) -> String {
    format!("{} {} {}", v[0], v[1], v[2])
}

fn quat_of_rpy(rpy: [f64; 3]) -> UnitQuaternion<f64> {
    UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2])
}

fn fmt_quat(q: &UnitQuaternion<f64>) -> String {
    format!("{} {} {} {}", q.w, q.i, q.j, q.k)
}

impl Converter<'_> {
    fn err(&self, element: String, message: impl Into<String>) -> MjcfError {
        MjcfError::Element {
            path: self.path.to_owned(),
            element,
            message: message.into(),
        }
    }

    fn convert(&self, robot: &urdf_rs::Robot) -> Result<String, MjcfError> {
        let links: HashMap<&str, &urdf_rs::Link> =
            robot.links.iter().map(|l| (l.name.as_str(), l)).collect();
        if links.len() != robot.links.len() {
            return Err(self.err("robot".into(), "two links have the same name"));
        }
        let mut children: HashMap<&str, Vec<&urdf_rs::Joint>> = HashMap::new();
        let mut has_parent = HashSet::new();
        let mut joint_names = HashSet::new();
        for j in &robot.joints {
            let el = format!("joint \"{}\"", j.name);
            if !joint_names.insert(j.name.as_str()) {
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
                urdf_rs::JointType::Revolute
                | urdf_rs::JointType::Continuous
                | urdf_rs::JointType::Fixed => {}
                ref other => {
                    return Err(self.err(
                        el,
                        format!(
                            "joint type {other:?} is not supported (revolute, continuous, fixed)"
                        ),
                    ));
                }
            }
            children.entry(j.parent.link.as_str()).or_default().push(j);
        }
        let roots: Vec<&str> = robot
            .links
            .iter()
            .map(|l| l.name.as_str())
            .filter(|n| !has_parent.contains(n))
            .collect();
        let root = match roots.as_slice() {
            [root] => *root,
            [] => return Err(self.err("robot".into(), "the joints form a loop: no root link")),
            many => {
                return Err(self.err(
                    "robot".into(),
                    format!("more than one root link: {}", many.join(", ")),
                ));
            }
        };
        for m in &self.options.motors {
            if !joint_names.contains(m.joint.as_str()) {
                return Err(self.err(
                    format!("actuator \"{}\"", m.name),
                    format!("the URDF has no joint named \"{}\"", m.joint),
                ));
            }
            let j = robot
                .joints
                .iter()
                .find(|j| j.name == m.joint)
                .expect("checked");
            if j.joint_type == urdf_rs::JointType::Fixed {
                return Err(self.err(
                    format!("actuator \"{}\"", m.name),
                    format!("joint \"{}\" is fixed and cannot carry a motor", m.joint),
                ));
            }
        }
        if !(self.options.timestep.is_finite() && self.options.timestep > 0.0) {
            return Err(self.err(
                "option".into(),
                format!("time step must be positive, got {}", self.options.timestep),
            ));
        }

        let o = self.options;
        let mut s = String::new();
        let _ = writeln!(
            s,
            "<!-- Generated by `armbond mjcf` from a URDF and the parameter file; do not edit. -->"
        );
        let _ = writeln!(s, r#"<mujoco model="{}">"#, esc(&o.model_name));
        let _ = writeln!(
            s,
            r#"  <compiler angle="radian" inertiafromgeom="false" balanceinertia="false"/>"#
        );
        let _ = writeln!(
            s,
            r#"  <option timestep="{}" integrator="{}" gravity="0 0 {}">
    <flag energy="enable"/>
  </option>"#,
            o.timestep,
            o.integrator.mjcf_name(),
            -o.gravity
        );
        let _ = writeln!(s, "  <worldbody>");
        // The root link is the world side: its inertial (if any) is ignored, as
        // MuJoCo's URDF importer does for a link fused into the world.
        for j in children.get(root).into_iter().flatten() {
            self.body(&mut s, j, &links, &children, 2)?;
        }
        let _ = writeln!(s, "  </worldbody>");
        if !o.motors.is_empty() {
            let _ = writeln!(s, "  <actuator>");
            for m in &o.motors {
                let _ = writeln!(
                    s,
                    r#"    <general name="{}" joint="{}" gear="{}" dyntype="user" dynprm="{} {} {}" gaintype="fixed" gainprm="{}" biastype="none" ctrllimited="true" ctrlrange="{} {}"/>"#,
                    esc(&m.name),
                    esc(&m.joint),
                    m.gear_ratio,
                    m.motor.inductance,
                    m.motor.resistance,
                    m.motor.back_emf_constant,
                    m.motor.torque_constant,
                    -m.voltage_limit,
                    m.voltage_limit
                );
            }
            let _ = writeln!(s, "  </actuator>");
        }
        let _ = writeln!(s, "</mujoco>");
        Ok(s)
    }

    fn body(
        &self,
        s: &mut String,
        joint: &urdf_rs::Joint,
        links: &HashMap<&str, &urdf_rs::Link>,
        children: &HashMap<&str, Vec<&urdf_rs::Joint>>,
        depth: usize,
    ) -> Result<(), MjcfError> {
        let pad = "  ".repeat(depth);
        let link = links[joint.child.link.as_str()];
        let el = format!("link \"{}\"", link.name);
        let q = quat_of_rpy(joint.origin.rpy.0);
        let _ = writeln!(
            s,
            r#"{pad}<body name="{}" pos="{}" quat="{}">"#,
            esc(&link.name),
            fmt3(joint.origin.xyz.0),
            fmt_quat(&q)
        );
        // Inertial.
        let inertial = &link.inertial;
        let mass = inertial.mass.value;
        if !(mass.is_finite() && mass > 0.0) {
            return Err(self.err(
                el,
                format!("needs an <inertial> with a positive mass (got {mass}): MuJoCo cannot simulate a massless moving link"),
            ));
        }
        let i = &inertial.inertia;
        let tensor = Matrix3::new(
            i.ixx, i.ixy, i.ixz, i.ixy, i.iyy, i.iyz, i.ixz, i.iyz, i.izz,
        );
        if tensor.iter().any(|x| !x.is_finite()) {
            return Err(self.err(el, "inertia has a non-finite entry"));
        }
        let eig = tensor.symmetric_eigen();
        let mut ev: Vec<f64> = eig.eigenvalues.iter().copied().collect();
        ev.sort_by(f64::total_cmp);
        if ev[0] <= 0.0 {
            return Err(self.err(
                el,
                format!("inertia is not positive definite (principal moments {ev:?})"),
            ));
        }
        if ev[0] + ev[1] < ev[2] * (1.0 - 1e-12) {
            return Err(self.err(
                el,
                format!(
                    "inertia violates the triangle inequality: principal moments {ev:?} (A + B >= C fails)"
                ),
            ));
        }
        let iq = quat_of_rpy(inertial.origin.rpy.0);
        let pos = fmt3(inertial.origin.xyz.0);
        let diagonal = i.ixy == 0.0 && i.ixz == 0.0 && i.iyz == 0.0;
        if diagonal {
            let _ = writeln!(
                s,
                r#"{pad}  <inertial pos="{pos}" quat="{}" mass="{mass}" diaginertia="{} {} {}"/>"#,
                fmt_quat(&iq),
                i.ixx,
                i.iyy,
                i.izz
            );
        } else {
            // Full tensor: rotate into the body frame and let MuJoCo diagonalise.
            let r = iq.to_rotation_matrix();
            let b = r.matrix() * tensor * r.matrix().transpose();
            let _ = writeln!(
                s,
                r#"{pad}  <inertial pos="{pos}" mass="{mass}" fullinertia="{} {} {} {} {} {}"/>"#,
                b[(0, 0)],
                b[(1, 1)],
                b[(2, 2)],
                b[(0, 1)],
                b[(0, 2)],
                b[(1, 2)]
            );
        }
        // Joint.
        if joint.joint_type != urdf_rs::JointType::Fixed {
            let axis = joint.axis.xyz.0;
            let norm = axis.iter().map(|x| x * x).sum::<f64>().sqrt();
            if !(norm.is_finite() && norm > 1e-12) {
                return Err(self.err(
                    format!("joint \"{}\"", joint.name),
                    "axis must be a non-zero vector",
                ));
            }
            let armature: f64 = self
                .options
                .motors
                .iter()
                .filter(|m| m.joint == joint.name)
                .map(|m| m.rotor_inertia * m.gear_ratio * m.gear_ratio)
                .sum();
            let limits = if joint.joint_type == urdf_rs::JointType::Revolute {
                let (lo, hi) = (joint.limit.lower, joint.limit.upper);
                if lo.is_nan() || hi.is_nan() || lo > hi {
                    return Err(self.err(
                        format!("joint \"{}\"", joint.name),
                        format!("limit lower {lo} exceeds upper {hi}"),
                    ));
                }
                format!(r#"limited="true" range="{lo} {hi}""#)
            } else {
                r#"limited="false""#.to_owned()
            };
            let (damping, friction) = joint
                .dynamics
                .as_ref()
                .map_or((0.0, 0.0), |d| (d.damping, d.friction));
            let _ = writeln!(
                s,
                r#"{pad}  <joint name="{}" type="hinge" pos="0 0 0" axis="{}" {limits} armature="{armature}" damping="{damping}" frictionloss="{friction}"/>"#,
                esc(&joint.name),
                fmt3(axis.map(|x| x / norm)),
            );
        }
        // Visuals: geometry only, no collisions, no mass.
        for v in &link.visual {
            let vq = quat_of_rpy(v.origin.rpy.0);
            let (ty, size) = match &v.geometry {
                urdf_rs::Geometry::Box { size } => ("box", fmt3(size.0.map(|x| x / 2.0))),
                urdf_rs::Geometry::Cylinder { radius, length } => {
                    ("cylinder", format!("{radius} {}", length / 2.0))
                }
                urdf_rs::Geometry::Capsule { radius, length } => {
                    ("capsule", format!("{radius} {}", length / 2.0))
                }
                urdf_rs::Geometry::Sphere { radius } => ("sphere", format!("{radius}")),
                urdf_rs::Geometry::Mesh { .. } => continue,
            };
            let _ = writeln!(
                s,
                r#"{pad}  <geom type="{ty}" size="{size}" pos="{}" quat="{}" contype="0" conaffinity="0" group="1" mass="0"/>"#,
                fmt3(v.origin.xyz.0),
                fmt_quat(&vq)
            );
        }
        for j in children.get(link.name.as_str()).into_iter().flatten() {
            self.body(s, j, links, children, depth + 1)?;
        }
        let _ = writeln!(s, "{pad}</body>");
        Ok(())
    }
}

//! A robot given as MJCF: read from MuJoCo's compiled model into the robot
//! model a URDF fills, so everything downstream (the MJCF writer, the bond
//! graph, the harness) is unchanged.
//!
//! MuJoCo compiles the file (its defaults, its `inertiafromgeom`, its
//! `<frame>`s and its includes resolved); the compiled body tree is written
//! as a URDF document in memory (one link per body at its joint's anchor,
//! the body's orientation, its centre of mass and principal inertia with
//! their orientation; one joint per body, hinge or slide, its axis, range
//! and damping) and read by [`crate::robot::Robot::from_urdf_str`], which
//! validates it as it validates any URDF. Numbers are written in Rust's
//! shortest round-trip form, so they are MuJoCo's bits; orientations go
//! through roll-pitch-yaw, which costs round-off (1e-16) away from pitch
//! +-90 degrees.
//!
//! What the bond graph does not model is refused by name (a free or ball
//! joint, a body with several joints, tendons, equality constraints) or
//! switched off in both engines with a note (the file's actuators, replaced
//! by armbond's torque sources or the drive file's motors; contacts and
//! geoms; armature, `frictionloss`, joint stiffness and gravity
//! compensation), never silently ignored. Cost: O(bodies + joints).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

use crate::mujoco::{BodyField, JointType, Model};

/// Largest MJCF file read, bytes (as [`crate::input::MAX_MJCF_BYTES`]).
pub const MAX_MJCF_BYTES: u64 = crate::input::MAX_MJCF_BYTES;

/// An MJCF robot armbond cannot take.
#[derive(Debug, thiserror::Error)]
#[error("MJCF {path}: {element}: {message}")]
pub struct MjcfInputError {
    /// The file.
    pub path: PathBuf,
    /// The element, e.g. `joint "elbow"` or `the model`.
    pub element: String,
    /// Why.
    pub message: String,
}

/// The robot of a compiled MJCF model as URDF text, and the notes of what
/// was switched off.
pub fn urdf_of(model: &Model, path: &Path) -> Result<(String, Vec<String>), MjcfInputError> {
    let refuse = |element: String, message: String| MjcfInputError {
        path: path.to_owned(),
        element,
        message,
    };
    if model.ntendon() > 0 {
        return Err(refuse(
            "the model".into(),
            format!(
                "{} tendon(s): the bond graph models none; remove them or give a URDF",
                model.ntendon()
            ),
        ));
    }
    if model.neq() > 0 {
        return Err(refuse(
            "the model".into(),
            format!(
                "{} equality constraint(s): the bond graph models none (a coupled joint is a URDF <mimic>); remove them or give a URDF",
                model.neq()
            ),
        ));
    }
    let nbody = model.nbody();
    let body_name = |b: usize| {
        if b == 0 {
            "world".to_owned()
        } else {
            model
                .body_name(b)
                .filter(|n| !n.is_empty())
                .unwrap_or_else(|| format!("body_{b}"))
        }
    };
    let joint_name = |j: usize| {
        model
            .joint_name(j)
            .filter(|n| !n.is_empty())
            .unwrap_or_else(|| format!("joint_{j}"))
    };
    let (pos, quat) = (
        model.body_array(BodyField::Pos),
        model.body_array(BodyField::Quat),
    );
    let (ipos, iquat) = (
        model.body_array(BodyField::Ipos),
        model.body_array(BodyField::Iquat),
    );
    let (mass, inertia) = (
        model.body_array(BodyField::Mass),
        model.body_array(BodyField::Inertia),
    );
    let parent = model.body_parentid();
    let (jntnum, jntadr) = (model.body_jntnum(), model.body_jntadr());
    let mut notes = Vec::new();
    let mut armature = Vec::new();
    let mut frictionloss = Vec::new();
    let mut stiffness = Vec::new();
    let mut gravcomp = Vec::new();
    // Each body's link frame sits at its joint's anchor (the body's origin
    // without a joint), oriented as the body.
    let mut anchor = vec![Vector3::zeros(); nbody];
    let v3 = |a: &[f64], k: usize| Vector3::new(a[3 * k], a[3 * k + 1], a[3 * k + 2]);
    let q4 = |a: &[f64], k: usize| {
        UnitQuaternion::from_quaternion(Quaternion::new(
            a[4 * k],
            a[4 * k + 1],
            a[4 * k + 2],
            a[4 * k + 3],
        ))
    };
    let mut links = String::new();
    let mut joints = String::new();
    let xml = crate::robot::mjcf::esc;
    for b in 1..nbody {
        let name = body_name(b);
        let joint = match jntnum[b] {
            0 => None,
            1 => Some(jntadr[b] as usize),
            n => {
                return Err(refuse(
                    format!("body \"{name}\""),
                    format!(
                        "{n} joints: armbond reads one joint per body (split the body, or give a URDF)"
                    ),
                ));
            }
        };
        if let Some(j) = joint {
            anchor[b] = v3(model.jnt_pos(), j);
        }
        if model.body_gravcomp(b) != 0.0 {
            gravcomp.push(name.clone());
        }
        let p = parent[b] as usize;
        let rot = q4(quat, b);
        let origin = v3(pos, b) + rot * anchor[b] - anchor[p];
        let (r, pi, y) = rot.euler_angles();
        let _ = write!(links, "  <link name=\"{}\">", xml(&name));
        if mass[b] > 0.0 {
            let c = v3(ipos, b) - anchor[b];
            let (ir, ip, iy) = q4(iquat, b).euler_angles();
            let _ = write!(
                links,
                "<inertial><origin xyz=\"{:?} {:?} {:?}\" rpy=\"{ir:?} {ip:?} {iy:?}\"/><mass value=\"{:?}\"/><inertia ixx=\"{:?}\" ixy=\"0\" ixz=\"0\" iyy=\"{:?}\" iyz=\"0\" izz=\"{:?}\"/></inertial>",
                c.x,
                c.y,
                c.z,
                mass[b],
                inertia[3 * b],
                inertia[3 * b + 1],
                inertia[3 * b + 2]
            );
        }
        let _ = writeln!(links, "</link>");
        let origin = format!(
            "<origin xyz=\"{:?} {:?} {:?}\" rpy=\"{r:?} {pi:?} {y:?}\"/>",
            origin.x, origin.y, origin.z
        );
        let family = format!(
            "<parent link=\"{}\"/><child link=\"{}\"/>",
            xml(&body_name(p)),
            xml(&name)
        );
        let Some(j) = joint else {
            let _ = writeln!(
                joints,
                "  <joint name=\"{}_weld\" type=\"fixed\">{family}{origin}</joint>",
                xml(&name)
            );
            continue;
        };
        let jname = joint_name(j);
        let kind = model.joint_type(j);
        if matches!(kind, JointType::Free | JointType::Ball) {
            return Err(refuse(
                format!("joint \"{jname}\""),
                format!(
                    "a {} joint: armbond reads hinge and slide joints of a fixed-base robot",
                    if kind == JointType::Free {
                        "free"
                    } else {
                        "ball"
                    }
                ),
            ));
        }
        let dof = model.joint_dof_adr(j);
        if model.dof_armature()[dof] != 0.0 {
            armature.push(jname.clone());
        }
        if model.dof_frictionloss()[dof] != 0.0 {
            frictionloss.push(jname.clone());
        }
        if model.jnt_stiffness()[j] != 0.0 {
            stiffness.push(jname.clone());
        }
        let (lo, hi) = (model.jnt_range()[2 * j], model.jnt_range()[2 * j + 1]);
        let limited = model.joint_limited(j);
        let urdf_type = match (kind, limited) {
            (JointType::Hinge, true) => "revolute",
            (JointType::Hinge, false) => "continuous",
            _ => "prismatic",
        };
        let limit = if limited {
            format!("<limit lower=\"{lo:?}\" upper=\"{hi:?}\" effort=\"0\" velocity=\"0\"/>")
        } else if kind == JointType::Slide {
            "<limit effort=\"0\" velocity=\"0\"/>".to_owned()
        } else {
            String::new()
        };
        let a = v3(model.jnt_axis(), j);
        let _ = writeln!(
            joints,
            "  <joint name=\"{}\" type=\"{urdf_type}\">{family}{origin}<axis xyz=\"{:?} {:?} {:?}\"/>{limit}<dynamics damping=\"{:?}\"/></joint>",
            xml(&jname),
            a.x,
            a.y,
            a.z,
            model.dof_damping()[dof]
        );
    }
    for (list, what) in [
        (&armature, "armature (MuJoCo's reflected rotor inertia)"),
        (
            &frictionloss,
            "frictionloss (MuJoCo's dry friction, a constraint)",
        ),
        (&stiffness, "joint stiffness (springs)"),
        (&gravcomp, "gravity compensation (gravcomp)"),
    ] {
        if !list.is_empty() {
            notes.push(format!(
                "{what} switched off in both engines (the bond graph does not read it from MJCF): {}",
                list.join(", ")
            ));
        }
    }
    if model.nu() > 0 {
        notes.push(format!(
            "the file's {} actuator(s) replaced by armbond's (torque sources, or the drive file's DC motors)",
            model.nu()
        ));
    }
    notes.push(
        "geoms and contacts switched off in both engines (armbond's MJCF has no geoms)".into(),
    );
    let mut urdf = String::new();
    let _ = writeln!(urdf, "<?xml version=\"1.0\"?>");
    let robot = path
        .file_stem()
        .map_or_else(|| "mjcf".to_owned(), |s| s.to_string_lossy().into_owned());
    let _ = writeln!(urdf, "<robot name=\"{}\">", xml(&robot));
    let _ = writeln!(urdf, "  <link name=\"world\"/>");
    urdf.push_str(&links);
    urdf.push_str(&joints);
    let _ = writeln!(urdf, "</robot>");
    Ok((urdf, notes))
}
